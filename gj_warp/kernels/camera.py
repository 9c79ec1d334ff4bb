"""The first-person camera's scene, and what both of its traversals share: per-env view setup with frustum culling.

The scene of every env: the floor z = 0, four walls |x| = L or |y| = L from z = 0 to WALL_HEIGHT, the sky,
and K Pepper-like humans (a truncated-cone body, a spherical head, a dark face patch on the head and a dark
chest tablet on the heading side). ``view_setup_kernel`` runs once per env: it builds the camera frame and
writes the list of humans inside the view frustum, each with a conservative screen-space box. The pixel
kernels then test only the listed humans whose box holds the pixel.

Two traversals share these primitives, the culled lists, the background's closed-form intersection and the shading
function (``shade_hit``), so they can only disagree where a ray passes within a fraction of a pixel of an edge:
- ``analytic_rgb`` (camera_analytic.py) intersects the ray with each primitive in closed form;
- ``sphere_rgb`` (camera_sdf.py) sphere-traces the signed distance field of the same scene.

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


# ---- the background in closed form, and the rays of a pixel ----------------------------------------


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


# ---- thread layouts, and writing pixels ----------------------------------------------------------------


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
# (camera_analytic.column_background), so a pixel whose box holds no listed human is coloured without its ray,
# division or shading.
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
