"""Warp kernels of the DEM domain: one contact-force kernel and one integrator, nothing else per step.

Every contact (particle-particle, ground plane, section wall, bucket mesh) goes through one
:func:`contact` function: a linear spring-dashpot normal force with optional cohesion, a tangential
spring whose elongation is the contact's history (Coulomb-capped, the spring slips at the cap), and
elastic-plastic rolling and twisting resistance springs. Each particle gathers its own forces (no
atomics on particles), so a step is deterministic on the CPU and on the GPU; only the bucket's draft
force is an atomic sum.

History: a particle keeps ``MAX_NEIGHBOURS`` (neighbour id, tangential elongation, rolling angle)
slots and one per boundary (ground, four walls, bucket); elongations sit in the first half of the
history arrays' columns, rolling angles (their tangential part) and twist angles (their normal part)
in the second. The force kernel reads last step's slots and writes this step's into a second buffer;
the caller swaps them.
"""

from __future__ import annotations

import warp as wp

__all__ = ["BOUNDARY_SLOTS", "MAX_NEIGHBOURS", "Params", "forces", "integrate", "max_speed_sq"]

MAX_NEIGHBOURS = 16
BOUNDARY_SLOTS = 6  # ground, walls x-, x+, y-, y+, bucket


@wp.struct
class Params:
    dt: float
    gravity: float
    kn: float  # normal stiffness [N/m]
    kt: float  # tangential stiffness [N/m]
    damping: float  # normal/tangential damping ratio [-]
    mu: float  # particle-particle friction [-]
    mu_wall: float  # particle-ground/wall friction [-]
    mu_bucket: float  # particle-bucket friction [-]
    mu_roll: float  # rolling-resistance coefficient [-]
    mu_roll_wall: float  # rolling resistance on the ground and the walls (a rough floor) [-]
    cohesion_n: float  # cohesive pull of a particle-particle contact [N]
    search_radius: float  # hash-grid query radius [m] (2 r_max + skin)
    bucket_reach: float  # bounding-sphere radius of the bucket mesh around its frame origin [m]


@wp.func
def contact(
    n: wp.vec3, delta: float, v_rel: wp.vec3, w_rel: wp.vec3, xi_old: wp.vec3, rho_old: wp.vec3,
    m_eff: float, r_eff: float, i_eff: float, mu: float, mu_roll: float, cohesion: float, p: Params,
):
    """Force on the particle (normal ``n`` points to it), the new tangential elongation, the rolling
    and twisting torque and the new rolling and twist angles (one vector: tangential and normal part).

    Rolling resistance is an elastic-plastic spring on the relative rolling angle (Ai et al. 2011,
    stiffness ``2.25 mu_r^2 r_eff^2 k_n``, capped at ``mu_r r_eff f_n``, damped below the cap): it
    holds a sphere still on a slope, where a constant torque that only opposes a spin lets it creep
    and a heap never comes to rest (``i_eff`` is the pair's effective moment of inertia, for the
    damper).
    """
    vn = wp.dot(v_rel, n)
    vt = v_rel - vn * n
    c = 2.0 * p.damping * wp.sqrt(p.kn * m_eff)
    fn = wp.max(p.kn * delta - c * vn, 0.0)
    # Keep the old elongation in the current tangent plane (the contact rotates with the pair).
    xi = xi_old - wp.dot(xi_old, n) * n + vt * p.dt
    ft = -p.kt * xi - c * vt
    cap = mu * fn
    ftl = wp.length(ft)
    if ftl > cap:
        if ftl > 0.0:
            ft = ft * (cap / ftl)
        xi = -ft / p.kt  # the spring slips to the Coulomb cap
    wn = wp.dot(w_rel, n)
    wt = w_rel - wn * n  # rolling
    rho = rho_old - wp.dot(rho_old, n) * n + wt * p.dt
    kr = 2.25 * mu_roll * mu_roll * r_eff * r_eff * p.kn
    torque = -kr * rho
    rcap = mu_roll * r_eff * fn
    tl = wp.length(torque)
    if tl > rcap:
        # Full mobilisation: the spring torque stays at the cap and the damper is off (Ai et al.'s
        # f = 0); a damper inside the cap reset the spring by its own torque every step, and a
        # lightly loaded cage of spheres then rang at the contact frequency without coming to rest.
        torque = torque * (rcap / tl)
        rho = -torque / kr
    else:
        torque = torque - 2.0 * p.damping * wp.sqrt(kr * i_eff) * wt
    # Twisting (spin about n): the contact patch of radius a = mu_r r_eff that the rolling resistance
    # stands for, with tangential springs over it (stiffness kt a^2 / 2) slipping at the torsional
    # friction of a uniformly loaded disc, 2/3 mu a f_n. Without it a sphere spinning on one contact
    # keeps its spin for ever and a heap never comes to rest.
    a = mu_roll * r_eff
    ktw = 0.5 * p.kt * a * a
    tw = wp.dot(rho_old, n) + wn * p.dt  # the twist angle rides in the normal part of the history
    ttw = -ktw * tw
    twcap = 2.0 / 3.0 * mu * a * fn
    if wp.abs(ttw) > twcap:
        ttw = wp.sign(ttw) * twcap
        tw = -ttw / ktw
    else:
        ttw = ttw - 2.0 * p.damping * wp.sqrt(ktw * i_eff) * wn
    return (fn - cohesion) * n + ft, xi, torque + ttw * n, rho + tw * n


@wp.func
def _find(ids: wp.array2d(dtype=wp.int32), i: int, j: int) -> int:
    for k in range(MAX_NEIGHBOURS):
        idk = ids[i, k]
        if idk == j:
            return k
        if idk < 0:  # slots fill from the front: the rest are empty
            return -1
    return -1


@wp.kernel
def forces(
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    w: wp.array(dtype=wp.vec3),
    radius: wp.array(dtype=float),
    mass: wp.array(dtype=float),
    active: wp.array(dtype=wp.int32),
    env: wp.array(dtype=wp.int32),
    ids_old: wp.array2d(dtype=wp.int32),
    xi_old: wp.array2d(dtype=wp.vec3),
    bxi_old: wp.array2d(dtype=wp.vec3),
    walls: wp.array2d(dtype=wp.vec4),  # per env and side: (axis, position, inward sign, top z)
    mesh: wp.uint64,
    bucket_pose: wp.array2d(dtype=wp.transform),  # (step, env): bucket frame -> world (model frame)
    bucket_v: wp.array2d(dtype=wp.vec3),  # (step, env): lip velocity [m/s]
    bucket_w: wp.array2d(dtype=wp.vec3),  # (step, env): angular velocity [rad/s]
    step: wp.array(dtype=wp.int32),
    params: wp.array(dtype=Params),  # one per pile (its material); dt is the same in all
    ids_new: wp.array2d(dtype=wp.int32),
    xi_new: wp.array2d(dtype=wp.vec3),
    bxi_new: wp.array2d(dtype=wp.vec3),
    force: wp.array(dtype=wp.vec3),
    torque: wp.array(dtype=wp.vec3),
    roll: wp.array(dtype=wp.vec3),
    draft: wp.array2d(dtype=wp.vec3),  # (step, env): force of the particles on the bucket [N]
):
    i = wp.tid()
    e = env[i]
    p = params[e]
    for k in range(MAX_NEIGHBOURS):
        ids_new[i, k] = -1
    for k in range(2 * BOUNDARY_SLOTS):
        bxi_new[i, k] = wp.vec3(0.0)
    if active[i] == 0:
        force[i] = wp.vec3(0.0)
        torque[i] = wp.vec3(0.0)
        roll[i] = wp.vec3(0.0)
        return
    xi_ = x[i]
    vi = v[i]
    wi = w[i]
    ri = radius[i]
    mi = mass[i]
    f = wp.vec3(0.0, 0.0, -p.gravity * mi)
    inertia = 0.4 * mi * ri * ri
    t = wp.vec3(0.0)
    tr_sum = wp.vec3(0.0)
    slot = int(0)  # noqa: RUF046, UP018 (Warp: a mutable loop variable)
    query = wp.hash_grid_query(grid, xi_, p.search_radius)
    j = int(0)  # noqa: RUF046, UP018
    while wp.hash_grid_query_next(query, j):
        if j == i or active[j] == 0:
            continue
        d = xi_ - x[j]
        dist = wp.length(d)
        rsum = ri + radius[j]
        if dist >= rsum or dist < 1.0e-9 or slot >= MAX_NEIGHBOURS:
            continue
        n = d / dist
        wj = w[j]
        vrel = vi - v[j] - wp.cross(wi, n) * ri - wp.cross(wj, n) * radius[j]
        k_old = _find(ids_old, i, j)
        h = wp.vec3(0.0)
        hr = wp.vec3(0.0)
        if k_old >= 0:
            h = xi_old[i, k_old]
            hr = xi_old[i, MAX_NEIGHBOURS + k_old]
        r_eff = ri * radius[j] / rsum
        m_eff = mi * mass[j] / (mi + mass[j])
        ij = 0.4 * mass[j] * radius[j] * radius[j]
        i_eff = inertia * ij / (inertia + ij)
        fc, h_new, tr, hr_new = contact(n, rsum - dist, vrel, wi - wj, h, hr, m_eff, r_eff, i_eff, p.mu,
                                        p.mu_roll, p.cohesion_n, p)
        f += fc
        t += wp.cross(-ri * n, fc)
        tr_sum += tr
        ids_new[i, slot] = j
        xi_new[i, slot] = h_new
        xi_new[i, MAX_NEIGHBOURS + slot] = hr_new
        slot += 1
    # Ground plane z = 0.
    if xi_[2] < ri:
        n = wp.vec3(0.0, 0.0, 1.0)
        vrel = vi - wp.cross(wi, n) * ri
        fc, h_new, tr, hr_new = contact(n, ri - xi_[2], vrel, wi, bxi_old[i, 0], bxi_old[i, BOUNDARY_SLOTS],
                                        mi, ri, inertia, p.mu_wall, p.mu_roll_wall, 0.0, p)
        f += fc
        t += wp.cross(-ri * n, fc)
        tr_sum += tr
        bxi_new[i, 0] = h_new
        bxi_new[i, BOUNDARY_SLOTS] = hr_new
    # Section walls: vertical half-spaces holding the cut sides of a section.
    for s in range(4):
        wall = walls[e, s]
        if wall[1] != wall[1] or xi_[2] > wall[3]:  # NaN position: that side is open
            continue
        axis = int(wall[0])
        dist = wall[2] * (xi_[axis] - wall[1])
        if dist < ri:
            n = wp.vec3(0.0)
            n[axis] = wall[2]
            vrel = vi - wp.cross(wi, n) * ri
            fc, h_new, tr, hr_new = contact(n, ri - dist, vrel, wi, bxi_old[i, 1 + s],
                                            bxi_old[i, BOUNDARY_SLOTS + 1 + s], mi, ri, inertia, p.mu_wall,
                                            p.mu_roll_wall, 0.0, p)
            f += fc
            t += wp.cross(-ri * n, fc)
            tr_sum += tr
            bxi_new[i, 1 + s] = h_new
            bxi_new[i, BOUNDARY_SLOTS + 1 + s] = hr_new
    # The kinematic bucket: the closest point of its mesh, queried in the bucket frame.
    s_idx = step[0]
    pose = bucket_pose[s_idx, e]
    rel = xi_ - wp.transform_get_translation(pose)
    if wp.length(rel) < p.bucket_reach + ri:
        local = wp.transform_point(wp.transform_inverse(pose), xi_)
        q = wp.mesh_query_point_sign_normal(mesh, local, ri)
        if q.result:
            cp = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
            dl = local - cp
            dd = wp.length(dl)
            if dd > 1.0e-9:
                n_local = dl / dd * q.sign
                delta = ri - dd * q.sign
                n = wp.transform_vector(pose, n_local)
                c_world = wp.transform_point(pose, cp)
                # Velocity of the bucket's surface at the contact: v + omega x r.
                arm = c_world - wp.transform_get_translation(pose)
                vb = bucket_v[s_idx, e] + wp.cross(bucket_w[s_idx, e], arm)
                vrel = vi - wp.cross(wi, n) * ri - vb
                fc, h_new, tr, hr_new = contact(n, delta, vrel, wi - bucket_w[s_idx, e], bxi_old[i, 5],
                                                bxi_old[i, BOUNDARY_SLOTS + 5], mi, ri, inertia, p.mu_bucket,
                                                p.mu_roll, 0.0, p)
                f += fc
                t += wp.cross(-ri * n, fc)
                tr_sum += tr
                bxi_new[i, 5] = h_new
                bxi_new[i, BOUNDARY_SLOTS + 5] = hr_new
                wp.atomic_add(draft, s_idx, e, -fc)
    force[i] = f
    torque[i] = t
    roll[i] = tr_sum


@wp.kernel
def integrate(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    w: wp.array(dtype=wp.vec3),
    radius: wp.array(dtype=float),
    mass: wp.array(dtype=float),
    active: wp.array(dtype=wp.int32),
    force: wp.array(dtype=wp.vec3),
    torque: wp.array(dtype=wp.vec3),
    roll: wp.array(dtype=wp.vec3),
    step: wp.array(dtype=wp.int32),
    last_step: int,
    p: Params,
):
    """Semi-implicit Euler; thread 0 advances the bucket's step index (read by the next force launch)."""
    i = wp.tid()
    if i == 0:
        step[0] = wp.min(step[0] + 1, last_step)
    if active[i] == 0:
        return
    m = mass[i]
    inertia = 0.4 * m * radius[i] * radius[i]
    v[i] = v[i] + force[i] * (p.dt / m)
    w1 = w[i] + torque[i] * (p.dt / inertia)
    w[i] = w1 + roll[i] * (p.dt / inertia)
    x[i] = x[i] + v[i] * p.dt


@wp.kernel
def max_speed_sq(v: wp.array(dtype=wp.vec3), active: wp.array(dtype=wp.int32), env: wp.array(dtype=wp.int32),
                 out: wp.array(dtype=float)):
    """Per env: the largest squared speed of its active particles (``out`` zeroed by the caller)."""
    i = wp.tid()
    if active[i] != 0:
        wp.atomic_max(out, env[i], wp.dot(v[i], v[i]))
