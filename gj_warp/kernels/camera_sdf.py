"""Sphere tracing of the camera scene's signed distance field: the reference traversal of camera_analytic.py.

It marches min(floor, walls, humans) with the same primitives, culled lists and shading as the analytic
traversal, stops within a fraction of a pixel's footprint of a surface, and shades the primitive nearest to
where it stopped. Shapes without a closed-form intersection only need an SDF here.

Empty space is skipped with bounding volumes: a ray marches only where it is inside the bounding cylinder
of a listed human (radius HUMAN_RADIUS, floor to HUMAN_HEIGHT), from where it enters the first to where it
leaves the last or meets the floor or a wall. Everywhere else the scene is planes, which the march would
only approach geometrically (a ray grazing the floor of a 49 m room takes hundreds of steps), so a ray that
meets no human's cylinder, or leaves them without a hit, takes the background's closed-form intersection,
the one the analytic traversal uses.
"""

import warp as wp

from .camera import (
    BIG,
    BODY_TOP,
    BODY_TOP_RADIUS,
    CAMERA_HEIGHT,
    HEAD_RADIUS,
    HEAD_Z,
    HUMAN_HEIGHT,
    HUMAN_RADIUS,
    PRIM_BODY,
    PRIM_FLOOR,
    PRIM_HEAD,
    PRIM_WALL_XNEG,
    PRIM_WALL_XPOS,
    PRIM_WALL_YNEG,
    PRIM_WALL_YPOS,
    WALL_HEIGHT,
    CameraParams,
    ViewLists,
    column_u,
    in_box,
    intersect_background,
    ray_direction,
    row_v,
    unravel_pixel,
    shade_hit,
    to_bytes,
    write_pixel,
    write_quad,
)

wp.set_module_options({"enable_backward": False})


@wp.func
def sdf_body(p: wp.vec3) -> float:
    """Exact distance to the truncated-cone body (Quilez's capped cone in the (radius, z) half-plane)."""
    half_h = 0.5 * BODY_TOP
    q = wp.vec2(wp.sqrt(p[0] * p[0] + p[1] * p[1]), p[2] - half_h)
    k1 = wp.vec2(BODY_TOP_RADIUS, half_h)
    k2 = wp.vec2(BODY_TOP_RADIUS - HUMAN_RADIUS, 2.0 * half_h)
    cap_r = BODY_TOP_RADIUS
    if q[1] < 0.0:
        cap_r = HUMAN_RADIUS
    ca = wp.vec2(q[0] - wp.min(q[0], cap_r), wp.abs(q[1]) - half_h)
    cb = q - k1 + k2 * wp.clamp(wp.dot(k1 - q, k2) / wp.dot(k2, k2), 0.0, 1.0)
    s = 1.0
    if cb[0] < 0.0 and ca[1] < 0.0:
        s = -1.0
    return s * wp.sqrt(wp.min(wp.dot(ca, ca), wp.dot(cb, cb)))


@wp.func
def sdf_head(p: wp.vec3) -> float:
    return wp.length(p - wp.vec3(0.0, 0.0, HEAD_Z)) - HEAD_RADIUS


@wp.func
def sdf_walls(p: wp.vec3, half: float) -> float:
    """Distance from a point inside the room to the wall slabs |x| >= L or |y| >= L, 0 <= z <= WALL_HEIGHT."""
    gap = half - wp.max(wp.abs(p[0]), wp.abs(p[1]))
    above = p[2] - WALL_HEIGHT
    if above <= 0.0:
        return gap
    g = wp.max(gap, 0.0)
    return wp.sqrt(g * g + above * above)


@wp.func
def sdf_humans(p: wp.vec3, candidates: int, count: int, n: int, views: ViewLists) -> float:
    d = BIG
    for c in range(count):
        if (candidates >> c) & 1 != 0:
            h = views.human[n, c]
            local = wp.vec3(p[0] - h[0], p[1] - h[1], p[2])
            d = wp.min(d, wp.min(sdf_body(local), sdf_head(local)))
    return d


@wp.func
def cylinder_interval(ox: float, oy: float, d: wp.vec3, t_low: float, t_high: float):
    """Widen [t_low, t_high] (depths along d, t_low > t_high when empty) by the stretch of the ray from
    (ox, oy, CAMERA_HEIGHT), relative to a human's floor centre, inside its bounding cylinder."""
    a = d[0] * d[0] + d[1] * d[1]
    b = ox * d[0] + oy * d[1]
    c = ox * ox + oy * oy - HUMAN_RADIUS * HUMAN_RADIUS
    disc = b * b - a * c
    if disc < 0.0 or a < 1.0e-12:
        return t_low, t_high
    root = wp.sqrt(disc)
    enter = wp.max((-b - root) / a, 0.0)
    leave = (-b + root) / a
    if d[2] > 1.0e-9:
        leave = wp.min(leave, (HUMAN_HEIGHT - CAMERA_HEIGHT) / d[2])  # the camera is below the cylinder's top
    if leave <= enter:
        return t_low, t_high
    return wp.min(t_low, enter), wp.max(t_high, leave)


@wp.func
def sphere_rgb(
    params: CameraParams,
    palette: wp.array(dtype=wp.vec3),
    views: ViewLists,
    cam: wp.vec4,
    count: int,
    n: int,
    j: int,
    v: float,
) -> wp.vec3:
    """Colour of pixel column j at ray slope v: sphere tracing of min(floor, walls, listed humans) where the ray
    is inside a listed human's bounding cylinder, then shading of the nearest primitive; the background in
    closed form elsewhere."""
    u = column_u(params, j)
    d = ray_direction(cam, u, v)
    # Humans whose screen box misses this pixel cannot be hit by its ray: leave them out of its field.
    candidates = int(0)
    for c in range(count):
        if in_box(views.box[n, c], u, v):
            candidates = candidates | (1 << c)

    half = params.room_half_size
    t_background, background = intersect_background(cam[0], cam[1], d, half)
    t_low = float(BIG)  # depths along d: where the ray is inside a candidate's bounding cylinder
    t_high = float(-BIG)
    for c in range(count):
        if (candidates >> c) & 1 != 0:
            h = views.human[n, c]
            t_low, t_high = cylinder_interval(cam[0] - h[0], cam[1] - h[1], d, t_low, t_high)
    t_high = wp.min(t_high, t_background)
    if t_low >= t_high:
        return shade_hit(background, wp.vec3(), wp.vec2(), wp.vec3(), params)

    origin = wp.vec3(cam[0], cam[1], CAMERA_HEIGHT)
    inv_len = 1.0 / wp.length(d)  # only rays that march need it: a square root and a division
    dn = d * inv_len
    t_end = t_high / inv_len  # metres along the normalised ray
    # Over-relaxed sphere tracing (Keinert et al. 2014): step omega * distance while consecutive unbounding
    # spheres still overlap, else step back and continue at omega = 1. Rays grazing a surface converge
    # geometrically at rate (1 - omega * slope), so omega near 2 nearly halves their step count.
    t = t_low / inv_len
    omega = params.relaxation
    previous = float(0.0)
    step_length = float(0.0)
    passed = bool(False)
    for step in range(params.max_steps):
        p = origin + t * dn
        dist = wp.min(wp.min(p[2], sdf_walls(p, half)), sdf_humans(p, candidates, count, n, views))
        if omega > 1.0 and dist + previous < step_length:
            step_length = step_length - omega * step_length  # back into the last safe sphere
            omega = 1.0
        else:
            if dist < t * params.hit_cone + 1.0e-5:
                break
            step_length = omega * dist
        previous = dist
        t += step_length
        if t > t_end:
            passed = True  # out of every cylinder, or at the background: nothing of a human is hit
            break
    if passed:
        return shade_hit(background, wp.vec3(), wp.vec2(), wp.vec3(), params)

    # Name the primitive nearest to where the march stopped.
    p = origin + t * dn
    prim = PRIM_FLOOR
    best = p[2]
    dw = sdf_walls(p, half)
    if dw < best:
        best = dw
        if wp.abs(p[0]) >= wp.abs(p[1]):
            prim = PRIM_WALL_XPOS
            if p[0] < 0.0:
                prim = PRIM_WALL_XNEG
        else:
            prim = PRIM_WALL_YPOS
            if p[1] < 0.0:
                prim = PRIM_WALL_YNEG
    slot = int(-1)
    for c in range(count):
        if (candidates >> c) & 1 != 0:
            h = views.human[n, c]
            local = wp.vec3(p[0] - h[0], p[1] - h[1], p[2])
            db = sdf_body(local)
            dh = sdf_head(local)
            if db < best:
                best = db
                prim = PRIM_BODY
                slot = c
            if dh < best:
                best = dh
                prim = PRIM_HEAD
                slot = c
    if slot < 0:
        return shade_hit(prim, wp.vec3(), wp.vec2(), wp.vec3(), params)
    h = views.human[n, slot]
    local = wp.vec3(p[0] - h[0], p[1] - h[1], p[2])
    base = palette[views.index[n, slot]]
    return shade_hit(prim, local, wp.vec2(h[2], h[3]), base, params)


# Thread layouts as in camera.py: a thread per pixel or per 4 pixels (1-D launches) on the GPU, per row
# on the CPU.


@wp.kernel(cuda_max_registers=48)  # 79 registers uncapped; capped, 2.36M -> 2.80M frames/s at 64x64 on an H100
def render_sphere_kernel(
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
        frames[t] = to_bytes(sphere_rgb(params, palette, views, views.camera[n], count, n, j, v))


@wp.kernel
def render_sphere_quad_kernel(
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
        c0 = sphere_rgb(params, palette, views, cam, count, n, j, v)
        c1 = sphere_rgb(params, palette, views, cam, count, n, j + 1, v)
        c2 = sphere_rgb(params, palette, views, cam, count, n, j + 2, v)
        c3 = sphere_rgb(params, palette, views, cam, count, n, j + 3, v)
        write_quad(words, q, to_bytes(c0), to_bytes(c1), to_bytes(c2), to_bytes(c3))


@wp.kernel
def render_sphere_rows_kernel(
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
        for j in range(params.width):
            rgb = sphere_rgb(params, palette, views, cam, count, n, j, v)
            write_pixel(frames, n, i, j, rgb)
