"""The camera's analytic traversal: closed-form ray intersection with the scene of camera.py, in five thread layouts.

The pixel kernels read the culled lists that camera.view_setup_kernel wrote and test only the listed humans whose
screen box holds the pixel; sphere tracing (camera_sdf.py) is the reference traversal of the same scene. The thread
layouts are described in camera.py.
"""

import warp as wp

from .camera import (
    BIG,
    BODY_SLOPE,
    BODY_TOP,
    BODY_TOP_RADIUS,
    CAMERA_HEIGHT,
    HEAD_RADIUS,
    HEAD_Z,
    HUMAN_RADIUS,
    PRIM_BODY,
    PRIM_FLOOR,
    PRIM_HEAD,
    PRIM_SKY,
    CameraParams,
    ViewLists,
    background_hit,
    column_u,
    floor_depth,
    in_box,
    ray_direction,
    row_v,
    shade_hit,
    to_bytes,
    unravel_column,
    unravel_pixel,
    unravel_strip,
    wall_hit,
    write_pixel,
    write_quad,
)

wp.set_module_options({"enable_backward": False})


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
