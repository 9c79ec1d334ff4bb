"""First-person camera: per-env view setup with frustum culling, and the analytic per-pixel traversal.

The scene of every env: the floor z = 0, four walls |x| = L or |y| = L from z = 0 to WALL_HEIGHT, the sky,
and K Pepper-like humans (a truncated-cone body, a spherical head, a dark face patch on the head and a dark
chest tablet on the heading side). ``view_setup_kernel`` runs once per env: it builds the camera frame and
writes the list of humans inside the view frustum, each with a conservative screen-space box. The pixel
kernels then test only the listed humans whose box holds the pixel.

Two traversals share these primitives, the culled lists and the shading function (``shade_hit``), so they
can only disagree where a ray passes within a fraction of a pixel of an edge:
- ``analytic_rgb`` (here) intersects the ray with each primitive in closed form;
- ``sphere_rgb`` (kernels/camera_sdf.py) sphere-traces the signed distance field of the same scene.

Ray directions are left unnormalised with forward component 1, so a ray parameter t is a depth in metres.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

CAMERA_HEIGHT = wp.constant(1.0)
CAMERA_AHEAD = wp.constant(0.1)
WALL_HEIGHT = wp.constant(2.0)
HUMAN_RADIUS = wp.constant(0.28)  # body radius at the floor: the physics radius
HUMAN_HEIGHT = wp.constant(1.27)
BODY_TOP = wp.constant(0.93)
BODY_TOP_RADIUS = wp.constant(0.15)
HEAD_RADIUS = wp.constant(0.17)
HEAD_Z = wp.constant(1.10)  # HUMAN_HEIGHT - HEAD_RADIUS: the head touches 1.27 m
BODY_SLOPE = wp.constant((0.15 - 0.28) / 0.93)  # d(radius)/dz of the body cone
FACE_COS = wp.constant(0.7)  # head points within ~45 degrees of the heading form the face patch
TABLET_COS = wp.constant(0.8)
TABLET_LOW = wp.constant(0.45)
TABLET_HIGH = wp.constant(0.72)
PATCH_DARKNESS = wp.constant(0.3)
AMBIENT = wp.constant(0.5)
DIFFUSE = wp.constant(0.5)
BIG = wp.constant(1.0e30)

PRIM_SKY = wp.constant(0)
PRIM_FLOOR = wp.constant(1)
PRIM_WALL_XPOS = wp.constant(2)
PRIM_WALL_XNEG = wp.constant(3)
PRIM_WALL_YPOS = wp.constant(4)
PRIM_WALL_YNEG = wp.constant(5)
PRIM_BODY = wp.constant(6)
PRIM_HEAD = wp.constant(7)


@wp.struct
class CameraParams:
    width: int
    height: int
    pixels_per_env: int  # width * height
    u_scale: float  # u = j * u_scale + u_first: the ray's sideways slope at column j
    u_first: float
    v_scale: float  # v = i * v_scale + v_first: the ray's upward slope at row i (row 0 at the top)
    v_first: float
    tan_half_width: float
    tan_half_height: float
    pixel_margin: float  # screen boxes are widened by this much (one pixel) against rounding
    room_half_size: float
    light: wp.vec3  # unit direction towards the light
    sky_rgb: wp.vec3  # background colours, already shaded (0..255 floats)
    floor_rgb: wp.vec3
    wall_xpos_rgb: wp.vec3
    wall_xneg_rgb: wp.vec3
    wall_ypos_rgb: wp.vec3
    wall_yneg_rgb: wp.vec3
    hit_cone: float  # sphere tracing stops at distance < t * hit_cone (a fraction of a pixel's footprint)
    max_steps: int
    relaxation: float  # sphere tracing's over-relaxation factor omega in [1, 2)


@wp.struct
class ViewLists:
    """What view_setup_kernel writes per env and every pixel kernel reads: the camera and the culled humans."""

    camera: wp.array(dtype=wp.vec4)  # (N,) eye_x, eye_y, f_x, f_y
    count: wp.array(dtype=wp.int32)  # (N,) listed humans; -1: leave this env's frame untouched
    box: wp.array2d(dtype=wp.vec4)  # (N, K) screen box u_low, u_high, v_low, v_high of each listed human
    human: wp.array2d(dtype=wp.vec4)  # (N, K) its x, y, cos(heading), sin(heading)
    index: wp.array2d(dtype=wp.int32)  # (N, K) its index k among the env's humans (its palette colour)


# ---- per-env view setup and frustum culling ------------------------------------------------------


@wp.func
def tangent_slope(angle: float) -> float:
    """tan(angle) for a screen-edge direction, or +-BIG once the tangent ray points backwards."""
    if angle <= -0.5 * wp.pi + 1.0e-4:
        return -BIG
    if angle >= 0.5 * wp.pi - 1.0e-4:
        return BIG
    return wp.tan(angle)


@wp.kernel
def view_setup_kernel(
    params: CameraParams,
    robot_pos: wp.array(dtype=wp.vec2),
    robot_forward: wp.array(dtype=wp.vec2),
    human_pos: wp.array2d(dtype=wp.vec2),
    human_heading: wp.array2d(dtype=wp.float32),
    mask: wp.array(dtype=wp.uint8),
    use_mask: int,
    views: ViewLists,
):
    """Per env: camera (eye_x, eye_y, f_x, f_y) and the humans whose bounding cylinder meets the frustum."""
    n = wp.tid()
    if use_mask != 0:
        if mask[n] == wp.uint8(0):
            views.count[n] = -1  # the pixel kernels leave this env's frame untouched
            return
    f = robot_forward[n]
    length = wp.length(f)
    if length > 1.0e-6:
        f = f / length
    else:
        f = wp.vec2(1.0, 0.0)
    eye = robot_pos[n] + CAMERA_AHEAD * f
    views.camera[n] = wp.vec4(eye[0], eye[1], f[0], f[1])

    count = int(0)
    for k in range(human_pos.shape[1]):
        rel = human_pos[n, k] - eye
        depth = wp.dot(rel, f)
        side = rel[0] * f[1] - rel[1] * f[0]  # along s = (f_y, -f_x), the image's right
        dist = wp.length(rel)
        u_low = -BIG
        u_high = BIG
        v_low = -BIG
        v_high = BIG
        if dist > HUMAN_RADIUS + 1.0e-4:
            # Exact horizontal extent of the bounding circle: the two tangent directions from the eye.
            centre = wp.atan2(side, depth)
            half = wp.asin(HUMAN_RADIUS / dist)
            u_low = tangent_slope(centre - half)
            u_high = tangent_slope(centre + half)
            nearest = depth - HUMAN_RADIUS
            if nearest > 1.0e-4:
                v_low = -CAMERA_HEIGHT / nearest
                v_high = (HUMAN_HEIGHT - CAMERA_HEIGHT) / nearest
        if depth > -HUMAN_RADIUS and u_high >= -params.tan_half_width and u_low <= params.tan_half_width:
            m = params.pixel_margin
            views.box[n, count] = wp.vec4(u_low - m, u_high + m, v_low - m, v_high + m)
            h = human_heading[n, k]
            views.human[n, count] = wp.vec4(human_pos[n, k][0], human_pos[n, k][1], wp.cos(h), wp.sin(h))
            views.index[n, count] = k
            count += 1
    views.count[n] = count


# ---- shared shading ------------------------------------------------------------------------------


@wp.func
def lambert(base: wp.vec3, normal: wp.vec3, light: wp.vec3) -> wp.vec3:
    return base * (AMBIENT + DIFFUSE * wp.max(wp.dot(normal, light), 0.0))


@wp.func
def shade_hit(prim: int, local: wp.vec3, heading: wp.vec2, base: wp.vec3, params: CameraParams) -> wp.vec3:
    """Colour of a hit; ``local`` is the hit point relative to the human's floor centre (humans only)."""
    if prim == PRIM_SKY:
        return params.sky_rgb
    if prim == PRIM_FLOOR:
        return params.floor_rgb
    if prim == PRIM_WALL_XPOS:
        return params.wall_xpos_rgb
    if prim == PRIM_WALL_XNEG:
        return params.wall_xneg_rgb
    if prim == PRIM_WALL_YPOS:
        return params.wall_ypos_rgb
    if prim == PRIM_WALL_YNEG:
        return params.wall_yneg_rgb
    radial = wp.vec2(local[0], local[1])
    radial_len = wp.max(wp.length(radial), 1.0e-6)
    if prim == PRIM_HEAD:
        normal = wp.normalize(local - wp.vec3(0.0, 0.0, HEAD_Z))
        colour = lambert(base, normal, params.light)
        if normal[0] * heading[0] + normal[1] * heading[1] > FACE_COS:
            colour = colour * PATCH_DARKNESS
        return colour
    if local[2] > BODY_TOP - 1.0e-3 and radial_len < BODY_TOP_RADIUS - 1.0e-3:
        return lambert(base, wp.vec3(0.0, 0.0, 1.0), params.light)  # the top of the body
    normal = wp.normalize(wp.vec3(radial[0] / radial_len, radial[1] / radial_len, -BODY_SLOPE))
    colour = lambert(base, normal, params.light)
    if local[2] > TABLET_LOW and local[2] < TABLET_HIGH:
        if wp.dot(radial, heading) > TABLET_COS * radial_len:
            colour = colour * PATCH_DARKNESS
    return colour


@wp.func
def to_byte(x: float) -> wp.uint8:
    return wp.uint8(int(wp.clamp(x + 0.5, 0.0, 255.0)))


@wp.func
def to_bytes(rgb: wp.vec3) -> wp.vec3ub:
    return wp.vec3ub(to_byte(rgb[0]), to_byte(rgb[1]), to_byte(rgb[2]))


@wp.func
def write_pixel(frames: wp.array4d(dtype=wp.uint8), n: int, i: int, j: int, rgb: wp.vec3):
    frames[n, i, j, 0] = to_byte(rgb[0])
    frames[n, i, j, 1] = to_byte(rgb[1])
    frames[n, i, j, 2] = to_byte(rgb[2])


@wp.func
def in_box(box: wp.vec4, u: float, v: float) -> bool:
    return u >= box[0] and u <= box[1] and v >= box[2] and v <= box[3]


# ---- analytic traversal ----------------------------------------------------------------------------


@wp.func
def wall_hit(ox: float, oy: float, d: wp.vec3, half: float):
    """Where a ray from (ox, oy) along d meets the nearer of the wall planes it heads for: (t, prim). It depends on
    d's horizontal part only, which every ray of an image column shares."""
    tx = BIG
    wall_x = PRIM_WALL_XPOS
    if d[0] > 1.0e-9:
        tx = (half - ox) / d[0]
    elif d[0] < -1.0e-9:
        tx = (-half - ox) / d[0]
        wall_x = PRIM_WALL_XNEG
    ty = BIG
    wall_y = PRIM_WALL_YPOS
    if d[1] > 1.0e-9:
        ty = (half - oy) / d[1]
    elif d[1] < -1.0e-9:
        ty = (-half - oy) / d[1]
        wall_y = PRIM_WALL_YNEG
    t_wall = tx
    wall = wall_x
    if ty < tx:
        t_wall = ty
        wall = wall_y
    return t_wall, wall


@wp.func
def floor_depth(v: float) -> float:
    """Depth at which a ray of upward slope v from CAMERA_HEIGHT meets the floor, BIG where it does not head down.
    It depends on v only, which every ray of an image row shares."""
    if v < 0.0:
        return -CAMERA_HEIGHT / v
    return BIG


@wp.func
def background_hit(t_floor: float, t_wall: float, wall: int, v: float):
    """Nearest of floor (met at depth t_floor, floor_depth), that wall (at depth t_wall, wall_hit) and sky for a ray
    of upward slope v from CAMERA_HEIGHT: (t, prim)."""
    if t_floor < t_wall:  # t_wall < BIG: a ray's horizontal part is never 0
        return t_floor, PRIM_FLOOR
    if CAMERA_HEIGHT + v * t_wall <= WALL_HEIGHT:
        return t_wall, wall
    return BIG, PRIM_SKY


@wp.func
def intersect_background(ox: float, oy: float, d: wp.vec3, half: float):
    """Nearest of floor, walls and sky for a ray from (ox, oy, CAMERA_HEIGHT): returns (t, prim)."""
    t_wall, wall = wall_hit(ox, oy, d, half)
    return background_hit(floor_depth(d[2]), t_wall, wall, d[2])


@wp.func
def intersect_human(px: float, py: float, d: wp.vec3, t_best: float):
    """Nearest hit closer than t_best on one human, ray origin (px, py, CAMERA_HEIGHT) relative to its
    floor centre: returns (t, prim), prim = PRIM_SKY when there is none."""
    t_hit = t_best
    prim = PRIM_SKY
    # Head: a sphere.
    oz = CAMERA_HEIGHT - HEAD_Z
    a = wp.dot(d, d)
    b = px * d[0] + py * d[1] + oz * d[2]
    c = px * px + py * py + oz * oz - HEAD_RADIUS * HEAD_RADIUS
    disc = b * b - a * c
    if disc >= 0.0:
        t = (-b - wp.sqrt(disc)) / a
        if t > 0.0 and t < t_hit:
            t_hit = t
            prim = PRIM_HEAD
    # Body side: radius(z) = HUMAN_RADIUS + BODY_SLOPE z, so along the ray radius = ra + rb t.
    ra = HUMAN_RADIUS + BODY_SLOPE * CAMERA_HEIGHT
    rb = BODY_SLOPE * d[2]
    qa = d[0] * d[0] + d[1] * d[1] - rb * rb
    qb = px * d[0] + py * d[1] - ra * rb
    qc = px * px + py * py - ra * ra
    disc = qb * qb - qa * qc
    if disc >= 0.0 and qa > 1.0e-9:
        t = (-qb - wp.sqrt(disc)) / qa
        z = CAMERA_HEIGHT + t * d[2]
        if t > 0.0 and t < t_hit and z >= 0.0 and z <= BODY_TOP:
            t_hit = t
            prim = PRIM_BODY
    # Body top: the disc z = BODY_TOP, seen from the camera above it.
    if d[2] < 0.0:
        t = (BODY_TOP - CAMERA_HEIGHT) / d[2]
        x = px + t * d[0]
        y = py + t * d[1]
        if t < t_hit and x * x + y * y <= BODY_TOP_RADIUS * BODY_TOP_RADIUS:
            t_hit = t
            prim = PRIM_BODY
    return t_hit, prim


@wp.func
def column_u(params: CameraParams, j: int) -> float:
    """The ray's sideways slope u at pixel column j."""
    return float(j) * params.u_scale + params.u_first


@wp.func
def row_v(params: CameraParams, i: int) -> float:
    """The ray's upward slope v at pixel row i."""
    return float(i) * params.v_scale + params.v_first


@wp.func
def ray_direction(cam: wp.vec4, u: float, v: float) -> wp.vec3:
    """The unnormalised ray f + u s + v z at slopes (u, v) from camera ``cam`` (x, y, forward x, forward y), s the
    forward vector turned right."""
    return wp.vec3(cam[2] + u * cam[3], cam[3] - u * cam[2], v)


@wp.func
def column_walls(params: CameraParams, cam: wp.vec4, u: float):
    """wall_hit for the rays of sideways slope u from camera ``cam``: (t, prim), the same for a whole column."""
    return wall_hit(cam[0], cam[1], ray_direction(cam, u, 0.0), params.room_half_size)


@wp.func
def column_humans(views: ViewLists, count: int, n: int, u: float) -> int:
    """Bit c set for each listed human c whose screen box spans slope u: the only ones a ray of that column
    can meet."""
    humans = int(0)
    for c in range(count):
        box = views.box[n, c]
        if u >= box[0] and u <= box[1]:
            humans = humans | (1 << c)
    return humans


@wp.func
def column_rays(params: CameraParams, views: ViewLists, cam: wp.vec4, count: int, n: int, j: int):
    """What every ray of pixel column j shares: its sideways slope u, column_humans and column_walls."""
    u = column_u(params, j)
    t_wall, wall = column_walls(params, cam, u)
    return u, column_humans(views, count, n, u), t_wall, wall


# What first_row looks for in a column: rows whose background is the floor, is not the sky, or whose upward slope is at
# most / below a bound.
ROW_FLOOR = wp.constant(0)
ROW_GROUND = wp.constant(1)
ROW_AT_MOST = wp.constant(2)
ROW_BELOW = wp.constant(3)


@wp.func
def row_is(params: CameraParams, kind: int, t_wall: float, wall: int, bound: float, i: int) -> bool:
    """Whether pixel row i is of ``kind`` in a column whose rays meet wall ``wall`` at depth t_wall (humans aside),
    with the same arithmetic as background_hit and row_humans."""
    v = row_v(params, i)
    if kind == ROW_AT_MOST:
        return v <= bound
    if kind == ROW_BELOW:
        return v < bound
    t, prim = background_hit(floor_depth(v), t_wall, wall, v)
    if kind == ROW_FLOOR:
        return prim == PRIM_FLOOR
    return prim != PRIM_SKY


@wp.func
def first_row(params: CameraParams, kind: int, t_wall: float, wall: int, bound: float) -> int:
    """The first pixel row of such a column that is of ``kind`` (row_is), or params.height where none is. Down the
    rows the upward slope falls, and with it, correctly rounded, the floor's depth and a ray's height at the wall, so
    rows of each kind are all those below one row: a binary search finds it in log2(height) tests, where a walk down
    the column would test (and divide) once a row."""
    low = int(0)
    high = params.height
    while low < high:
        mid = (low + high) // 2
        if row_is(params, kind, t_wall, wall, bound, mid):
            high = mid
        else:
            low = mid + 1
    return low


@wp.func
def box_rows(params: CameraParams, views: ViewLists, humans: int, count: int, n: int):
    """Rows [first, end) outside which no box of the listed humans of bit mask ``humans`` holds a pixel of the column
    (row_humans is 0 there): those whose slope lies between the lowest box bottom and the highest box top."""
    top = float(-BIG)
    bottom = float(BIG)
    if humans != 0:
        for c in range(count):
            if (humans >> c) & 1 != 0:
                box = views.box[n, c]
                top = wp.max(top, box[3])
                bottom = wp.min(bottom, box[2])
    if top < bottom:
        return int(0), int(0)
    return first_row(params, ROW_AT_MOST, 0.0, 0, top), first_row(params, ROW_BELOW, 0.0, 0, bottom)


@wp.func
def column_background(params: CameraParams, t_wall: float, wall: int):
    """What a column's rays meet where no listed human's box holds them, for background_bytes: (first floor row, first
    row that is not sky, the bytes of sky, wall and floor)."""
    floor_row = first_row(params, ROW_FLOOR, t_wall, wall, 0.0)
    ground_row = first_row(params, ROW_GROUND, t_wall, wall, 0.0)
    wall_rgb = shade_hit(wall, wp.vec3(), wp.vec2(), wp.vec3(), params)
    return floor_row, ground_row, to_bytes(params.sky_rgb), to_bytes(wall_rgb), to_bytes(params.floor_rgb)


@wp.func
def background_bytes(
    i: int, floor_row: int, ground_row: int, sky: wp.vec3ub, wall: wp.vec3ub, floor: wp.vec3ub
) -> wp.vec3ub:
    """to_bytes(analytic_rgb) of a pixel of row i whose box holds no listed human, from its column's
    column_background: the same bytes, without the row's ray, division, shading or conversion."""
    if i >= floor_row:
        return floor
    if i >= ground_row:
        return wall
    return sky


@wp.func
def row_humans(views: ViewLists, humans: int, count: int, n: int, v: float) -> int:
    """Those humans of bit mask ``humans`` whose screen box spans upward slope v. Given a column's column_humans, these
    are the humans whose box holds the pixel of slope v in that column, so its ray tests no box."""
    rows = int(0)
    if humans != 0:
        for c in range(count):
            if (humans >> c) & 1 != 0:
                box = views.box[n, c]
                if v >= box[2] and v <= box[3]:
                    rows = rows | (1 << c)
    return rows


@wp.func
def nearer_human(
    views: ViewLists, cam: wp.vec4, n: int, c: int, d: wp.vec3, t_best: float, prim: int, slot: int
):
    """(t_best, prim, slot) updated with listed human c, should the ray along d from camera ``cam`` meet it nearer."""
    h = views.human[n, c]
    t, p = intersect_human(cam[0] - h[0], cam[1] - h[1], d, t_best)
    if p != PRIM_SKY:
        return t, p, c
    return t_best, prim, slot


@wp.func
def analytic_rgb(
    params: CameraParams,
    palette: wp.array(dtype=wp.vec3),
    views: ViewLists,
    cam: wp.vec4,
    count: int,
    humans: int,
    n: int,
    u: float,
    v: float,
    t_floor: float,
    t_wall: float,
    wall: int,
) -> wp.vec3:
    """Colour of the pixel at ray slopes (u, v), whose row meets the floor at depth t_floor (floor_depth) and whose
    column meets wall ``wall`` at depth t_wall (column_walls): closed-form ray intersection with the background and
    the listed humans whose box holds the pixel, given as bit mask ``humans`` (column_humans & row_humans) or, -1,
    found here."""
    d = ray_direction(cam, u, v)
    t_best, prim = background_hit(t_floor, t_wall, wall, v)
    slot = int(-1)
    if humans < 0:
        for c in range(count):
            if in_box(views.box[n, c], u, v):
                t_best, prim, slot = nearer_human(views, cam, n, c, d, t_best, prim, slot)
    elif humans != 0:  # most pixels' boxes hold no human: their rays skip the loop and what it hoists (a division)
        for c in range(count):
            if (humans >> c) & 1 != 0:
                t_best, prim, slot = nearer_human(views, cam, n, c, d, t_best, prim, slot)
    if slot < 0:
        return shade_hit(prim, wp.vec3(), wp.vec2(), wp.vec3(), params)
    h = views.human[n, slot]
    local = wp.vec3(cam[0] - h[0] + t_best * d[0], cam[1] - h[1] + t_best * d[1], CAMERA_HEIGHT + t_best * d[2])
    base = palette[views.index[n, slot]]
    return shade_hit(prim, local, wp.vec2(h[2], h[3]), base, params)


# Five thread layouts. 'pixel': one thread per pixel of the (N, H, W) frames, consecutive threads on consecutive pixels
# of a row, so a warp's byte writes are contiguous and its rays alike. 'quad': one thread per 4 pixels of a row (W a
# multiple of 4), whose 12 bytes go out as three aligned 32-bit words, so the per-thread work (unravelling, the env's
# camera and culled list) and the store instructions are shared by 4 pixels. Both launch 1-D and unravel in 32-bit ints,
# because Warp unravels a 3-D launch with 64-bit divisions, which cost the GPU about as much as the pixel's ray.
# 'column' (analytic only, see gj_warp/camera.py): one thread per image column over (N, W), walking down its rows, so
# consecutive threads still write consecutive pixels of a row, while what every pixel of a column shares is done once:
# unravelling, the env's camera, the ray's sideways slope, which listed humans' boxes span the column and where its rays
# meet the walls (Nsight Compute on an H200 found the 'pixel' kernel bound by issuing instructions, most of them integer
# work around the ray, not by memory), and the rows where its background turns from sky to wall to floor
# (column_background), so a pixel whose box holds no listed human is coloured without its ray, division or shading.
# 'strip' (analytic only): one thread per 4 adjacent columns over (N, W / 4), walking down its rows as 'column' does,
# so each row's floor depth (where a ray is traced) and the loads of the boxes that span its columns (row_humans) are
# shared by 4 pixels and each row's 12 bytes go out as three 32-bit words as in 'quad', where 'pixel' and 'column'
# store a pixel's 3 bytes at one address (frames as an array of vec3ub: Warp's index wrap and 64-bit stride
# multiply, about 6 instructions in the PTX, once a pixel instead of once a byte).
# 'row': Warp runs a CPU launch serially, where a thread per image row over (N, H) does the same work with a fraction of
# the per-thread overhead. On the CPU all five give the same bytes; on the GPU the compiler fuses multiply-adds
# differently per kernel, and 'pixel' differs from the others on 2 to 6 pixels in 100,000 (an H200, 2026-12-21).


@wp.func
def unravel_pixel(t: int, params: CameraParams):
    """(n, i, j) of the t-th pixel of the (N, H, W) frames."""
    n = t // params.pixels_per_env
    r = t - n * params.pixels_per_env
    i = r // params.width
    return n, i, r - i * params.width


@wp.func
def unravel_column(t: int, params: CameraParams):
    """(n, j) of the t-th image column of the (N, H, W) frames, and the index of its top pixel among the N·H·W."""
    n = t // params.width
    j = t - n * params.width
    return n, j, n * params.pixels_per_env + j


@wp.func
def unravel_strip(t: int, params: CameraParams):
    """(n, j) of the t-th strip of 4 image columns (j its first; the width a multiple of 4) of the (N, H, W)
    frames, and the number of its top row's 4-pixel quad."""
    strips = params.width // 4
    n = t // strips
    j = 4 * (t - n * strips)
    return n, j, (n * params.pixels_per_env + j) // 4


@wp.func
def pack_bytes(a: wp.uint8, b: wp.uint8, c: wp.uint8, d: wp.uint8) -> wp.uint32:
    """Four bytes as one little-endian word: a in the lowest byte (CPUs and GPUs alike)."""
    low = wp.uint32(a) | (wp.uint32(b) << wp.uint32(8))
    return low | (wp.uint32(c) << wp.uint32(16)) | (wp.uint32(d) << wp.uint32(24))


@wp.func
def write_quad(words: wp.array(dtype=wp.uint32), q: int, c0: wp.vec3ub, c1: wp.vec3ub, c2: wp.vec3ub, c3: wp.vec3ub):
    """Pixels 4q .. 4q+3 (RGB bytes 12q .. 12q+11 of the frames) as three 32-bit words."""
    words[3 * q] = pack_bytes(c0[0], c0[1], c0[2], c1[0])
    words[3 * q + 1] = pack_bytes(c1[1], c1[2], c2[0], c2[1])
    words[3 * q + 2] = pack_bytes(c2[2], c3[0], c3[1], c3[2])


@wp.func
def pixel_rgb(
    params: CameraParams,
    palette: wp.array(dtype=wp.vec3),
    views: ViewLists,
    cam: wp.vec4,
    count: int,
    n: int,
    j: int,
    v: float,
    t_floor: float,
) -> wp.vec3:
    """analytic_rgb of pixel column j, every listed human a candidate."""
    u = column_u(params, j)
    t_wall, wall = column_walls(params, cam, u)
    return analytic_rgb(params, palette, views, cam, count, -1, n, u, v, t_floor, t_wall, wall)


# Register caps (CUDA only; the CPU ignores them): ptxas gave this kernel 56 registers a thread, the column kernel 91,
# so 8 and 4 warps per scheduler of 16; capped at 48 and 64 (16,384 envs, 64x64, on an H100) they run
# 12.8M -> 14.0M and 16.2M -> 20.9M frames/s there, 15.0M -> 16.8M and 18.4M -> 25.0M with fast math. 40 gave
# the pixel kernel no more and the column kernel less. The cap changes register allocation only, not the arithmetic.
@wp.kernel(cuda_max_registers=48)
def render_analytic_kernel(
    params: CameraParams,
    palette: wp.array(dtype=wp.vec3),
    views: ViewLists,
    frames: wp.array(dtype=wp.vec3ub),
):
    t = wp.tid()
    n, i, j = unravel_pixel(t, params)
    count = views.count[n]
    if count >= 0:
        v = row_v(params, i)
        rgb = pixel_rgb(params, palette, views, views.camera[n], count, n, j, v, floor_depth(v))
        frames[t] = to_bytes(rgb)


@wp.kernel
def render_analytic_quad_kernel(
    params: CameraParams,
    palette: wp.array(dtype=wp.vec3),
    views: ViewLists,
    words: wp.array(dtype=wp.uint32),
):
    q = wp.tid()
    n, i, j = unravel_pixel(4 * q, params)
    count = views.count[n]
    if count >= 0:
        cam = views.camera[n]
        v = row_v(params, i)
        t_floor = floor_depth(v)
        c0 = pixel_rgb(params, palette, views, cam, count, n, j, v, t_floor)
        c1 = pixel_rgb(params, palette, views, cam, count, n, j + 1, v, t_floor)
        c2 = pixel_rgb(params, palette, views, cam, count, n, j + 2, v, t_floor)
        c3 = pixel_rgb(params, palette, views, cam, count, n, j + 3, v, t_floor)
        write_quad(words, q, to_bytes(c0), to_bytes(c1), to_bytes(c2), to_bytes(c3))


@wp.kernel(cuda_max_registers=64)  # see render_analytic_kernel
def render_analytic_columns_kernel(
    params: CameraParams,
    palette: wp.array(dtype=wp.vec3),
    views: ViewLists,
    frames: wp.array(dtype=wp.vec3ub),
):
    n, j, top = unravel_column(wp.tid(), params)
    count = views.count[n]
    if count >= 0:
        cam = views.camera[n]
        u, humans, t_wall, wall = column_rays(params, views, cam, count, n, j)  # once per column, not per pixel
        floor_row, ground_row, sky, wall_bytes, floor = column_background(params, t_wall, wall)
        first, end = box_rows(params, views, humans, count, n)
        for i in range(params.height):
            rgb = background_bytes(i, floor_row, ground_row, sky, wall_bytes, floor)
            if i >= first and i < end:  # rows a listed human's box may hold
                v = row_v(params, i)
                rows = row_humans(views, humans, count, n, v)
                if rows != 0:  # only pixels whose box holds a listed human trace their ray
                    t_floor = floor_depth(v)
                    rgb = to_bytes(analytic_rgb(params, palette, views, cam, count, rows, n, u, v, t_floor, t_wall, wall))
            frames[top + i * params.width] = rgb  # one pixel's 3 bytes at one address


@wp.kernel
def render_analytic_strips_kernel(
    params: CameraParams,
    palette: wp.array(dtype=wp.vec3),
    views: ViewLists,
    words: wp.array(dtype=wp.uint32),
):
    n, j, quad = unravel_strip(wp.tid(), params)
    count = views.count[n]
    if count >= 0:
        cam = views.camera[n]
        u0, h0, t0, w0 = column_rays(params, views, cam, count, n, j)
        u1, h1, t1, w1 = column_rays(params, views, cam, count, n, j + 1)
        u2, h2, t2, w2 = column_rays(params, views, cam, count, n, j + 2)
        u3, h3, t3, w3 = column_rays(params, views, cam, count, n, j + 3)
        f0, g0, sky, r0, floor = column_background(params, t0, w0)
        f1, g1, sky, r1, floor = column_background(params, t1, w1)
        f2, g2, sky, r2, floor = column_background(params, t2, w2)
        f3, g3, sky, r3, floor = column_background(params, t3, w3)
        strip = h0 | h1 | h2 | h3
        first, end = box_rows(params, views, strip, count, n)
        quads_per_row = params.width // 4
        for i in range(params.height):
            c0 = background_bytes(i, f0, g0, sky, r0, floor)
            c1 = background_bytes(i, f1, g1, sky, r1, floor)
            c2 = background_bytes(i, f2, g2, sky, r2, floor)
            c3 = background_bytes(i, f3, g3, sky, r3, floor)
            if i >= first and i < end:  # rows a listed human's box may hold
                v = row_v(params, i)
                rows = row_humans(views, strip, count, n, v)  # the box loads, once per row, not per pixel
                if rows != 0:  # a row some listed box holds: its 4 pixels traced, an empty mask skipping the humans
                    t_floor = floor_depth(v)  # once per row of the strip: a division
                    c0 = to_bytes(analytic_rgb(params, palette, views, cam, count, h0 & rows, n, u0, v, t_floor, t0, w0))
                    c1 = to_bytes(analytic_rgb(params, palette, views, cam, count, h1 & rows, n, u1, v, t_floor, t1, w1))
                    c2 = to_bytes(analytic_rgb(params, palette, views, cam, count, h2 & rows, n, u2, v, t_floor, t2, w2))
                    c3 = to_bytes(analytic_rgb(params, palette, views, cam, count, h3 & rows, n, u3, v, t_floor, t3, w3))
            write_quad(words, quad + i * quads_per_row, c0, c1, c2, c3)


@wp.kernel
def render_analytic_rows_kernel(
    params: CameraParams,
    palette: wp.array(dtype=wp.vec3),
    views: ViewLists,
    frames: wp.array4d(dtype=wp.uint8),
):
    n, i = wp.tid()
    count = views.count[n]
    if count >= 0:
        cam = views.camera[n]
        v = row_v(params, i)
        t_floor = floor_depth(v)
        for j in range(params.width):
            rgb = pixel_rgb(params, palette, views, cam, count, n, j, v, t_floor)
            write_pixel(frames, n, i, j, rgb)
