"""Compiled inner loops of the variational optical flow of Section III-A/B, Eqs. (6) and (8).

Kernels (numba, single-threaded): backward warping of the second image and its
derivatives (bicubic or bilinear, with out-of-frame detection), second derivatives of the
warped gradients, one warping step of Eq. (6) (inner fixed point on the lagged Ψ' with
red-black block SOR on the flow), and the local energy density e(x) of Eq. (8). The Python driver with the coarse-to-fine pyramid is ``cuetrack.cues.flow``.

Conventions: arrays are ``(h, w)`` over the region of interest of one pyramid level,
flow in pixels of that level, ``u`` along x (columns), ``v`` along y (rows).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy", fastmath=True)
def warp_channels(channels, u, v, offset_x, offset_y, bicubic, out, valid, active):
    """Sample every channel of the second image at ``x + w(x)``.

    Parameters
    ----------
    channels : (H1, W1, C) float32
        Second image and its derivatives on the level's search grid (pixel-major).
    u, v : (h, w) float64
        Flow on the region of interest, level pixels.
    offset_x, offset_y : int
        Position of the region of interest's pixel (0, 0) in the search grid.
    bicubic : bool
        Catmull-Rom interpolation if True, bilinear otherwise.
    out : (h, w, C2) float64, C2 >= C
        Written: channels ``0..C-1`` of ``out``, the warped channels (edge-clamped where out
        of frame).
    valid : (h, w) bool
        Written: False where ``x + w(x)`` falls outside the search grid (out of frame).
    active : (h, w) bool
        Pixels to warp; elsewhere ``out`` is 0 and ``valid`` False.
    """
    height1, width1, num_channels = channels.shape
    height, width = u.shape
    for y in range(height):
        for x in range(width):
            if not active[y, x]:
                valid[y, x] = False
                for c in range(out.shape[2]):
                    out[y, x, c] = 0.0
                continue
            px = x + offset_x + u[y, x]
            py = y + offset_y + v[y, x]
            valid[y, x] = (px >= 0.0) & (py >= 0.0) & (px <= width1 - 1.0) & (py <= height1 - 1.0)
            px = min(max(px, 0.0), width1 - 1.0)
            py = min(max(py, 0.0), height1 - 1.0)
            ix = min(int(px), width1 - 1)
            iy = min(int(py), height1 - 1)
            fx = px - ix
            fy = py - iy
            if bicubic:
                # Catmull-Rom weights of the taps at offsets -1, 0, 1, 2.
                fx2 = fx * fx
                fy2 = fy * fy
                wx0 = 0.5 * (-fx2 * fx + 2.0 * fx2 - fx)
                wx1 = 0.5 * (3.0 * fx2 * fx - 5.0 * fx2) + 1.0
                wx2 = 0.5 * (-3.0 * fx2 * fx + 4.0 * fx2 + fx)
                wx3 = 0.5 * (fx2 * fx - fx2)
                wy0 = 0.5 * (-fy2 * fy + 2.0 * fy2 - fy)
                wy1 = 0.5 * (3.0 * fy2 * fy - 5.0 * fy2) + 1.0
                wy2 = 0.5 * (-3.0 * fy2 * fy + 4.0 * fy2 + fy)
                wy3 = 0.5 * (fy2 * fy - fy2)
                if ix >= 1 and iy >= 1 and ix + 2 < width1 and iy + 2 < height1:
                    # Interior: no clamping, contiguous taps.
                    if num_channels == 3:
                        # Unrolled 4 x 4 taps, direct indexing (no slices in the inner loop).
                        sum0 = 0.0
                        sum1 = 0.0
                        sum2 = 0.0
                        xa = ix - 1
                        for j in range(4):
                            if j == 0:
                                weight_y = wy0
                            elif j == 1:
                                weight_y = wy1
                            elif j == 2:
                                weight_y = wy2
                            else:
                                weight_y = wy3
                            row = iy - 1 + j
                            sum0 += weight_y * (
                                wx0 * channels[row, xa, 0]
                                + wx1 * channels[row, xa + 1, 0]
                                + wx2 * channels[row, xa + 2, 0]
                                + wx3 * channels[row, xa + 3, 0]
                            )
                            sum1 += weight_y * (
                                wx0 * channels[row, xa, 1]
                                + wx1 * channels[row, xa + 1, 1]
                                + wx2 * channels[row, xa + 2, 1]
                                + wx3 * channels[row, xa + 3, 1]
                            )
                            sum2 += weight_y * (
                                wx0 * channels[row, xa, 2]
                                + wx1 * channels[row, xa + 1, 2]
                                + wx2 * channels[row, xa + 2, 2]
                                + wx3 * channels[row, xa + 3, 2]
                            )
                        out[y, x, 0] = sum0
                        out[y, x, 1] = sum1
                        out[y, x, 2] = sum2
                        continue
                    for c in range(num_channels):
                        out[y, x, c] = 0.0
                    for j in range(4):
                        weight_y = wy0 if j == 0 else (wy1 if j == 1 else (wy2 if j == 2 else wy3))
                        taps = channels[iy - 1 + j, ix - 1 : ix + 3]
                        for c in range(num_channels):
                            out[y, x, c] += weight_y * (
                                wx0 * taps[0, c]
                                + wx1 * taps[1, c]
                                + wx2 * taps[2, c]
                                + wx3 * taps[3, c]
                            )
                    continue
                c0 = max(ix - 1, 0)
                c2 = min(ix + 1, width1 - 1)
                c3 = min(ix + 2, width1 - 1)
                r0 = max(iy - 1, 0)
                r2 = min(iy + 1, height1 - 1)
                r3 = min(iy + 2, height1 - 1)
                for c in range(num_channels):
                    s0 = (
                        wx0 * channels[r0, c0, c]
                        + wx1 * channels[r0, ix, c]
                        + wx2 * channels[r0, c2, c]
                        + wx3 * channels[r0, c3, c]
                    )
                    s1 = (
                        wx0 * channels[iy, c0, c]
                        + wx1 * channels[iy, ix, c]
                        + wx2 * channels[iy, c2, c]
                        + wx3 * channels[iy, c3, c]
                    )
                    s2 = (
                        wx0 * channels[r2, c0, c]
                        + wx1 * channels[r2, ix, c]
                        + wx2 * channels[r2, c2, c]
                        + wx3 * channels[r2, c3, c]
                    )
                    s3 = (
                        wx0 * channels[r3, c0, c]
                        + wx1 * channels[r3, ix, c]
                        + wx2 * channels[r3, c2, c]
                        + wx3 * channels[r3, c3, c]
                    )
                    out[y, x, c] = wy0 * s0 + wy1 * s1 + wy2 * s2 + wy3 * s3
            else:
                x2 = min(ix + 1, width1 - 1)
                y2 = min(iy + 1, height1 - 1)
                w00 = (1.0 - fx) * (1.0 - fy)
                w01 = fx * (1.0 - fy)
                w10 = (1.0 - fx) * fy
                w11 = fx * fy
                for c in range(num_channels):
                    out[y, x, c] = (
                        w00 * channels[iy, ix, c]
                        + w01 * channels[iy, x2, c]
                        + w10 * channels[y2, ix, c]
                        + w11 * channels[y2, x2, c]
                    )


@njit(cache=True, error_model="numpy", fastmath=True)
def warped_second_derivatives(warped):
    """Fill channels 3-5 (Ixx, Ixy, Iyy) of ``warped`` from its warped first derivatives.

    Central differences of the warped I1x, I1y on the ROI grid (one-sided at the ROI border);
    Ixy is the mean of d/dy I1x and d/dx I1y.
    """
    height, width, _ = warped.shape
    for y in range(height):
        ya = max(y - 1, 0)
        yb = min(y + 1, height - 1)
        scale_y = 1.0 / (yb - ya) if yb > ya else 0.0
        for x in range(width):
            xa = max(x - 1, 0)
            xb = min(x + 1, width - 1)
            scale_x = 1.0 / (xb - xa) if xb > xa else 0.0
            ixx = (warped[y, xb, 1] - warped[y, xa, 1]) * scale_x
            iyy = (warped[yb, x, 2] - warped[ya, x, 2]) * scale_y
            ixy = 0.5 * (
                (warped[yb, x, 1] - warped[ya, x, 1]) * scale_y
                + (warped[y, xb, 2] - warped[y, xa, 2]) * scale_x
            )
            warped[y, x, 3] = ixx
            warped[y, x, 4] = ixy
            warped[y, x, 5] = iyy


@njit(cache=True, error_model="numpy", fastmath=True)
def solve_warp(
    warped,
    image0_x,
    image0_y,
    image0,
    data_weight,
    mask,
    u,
    v,
    flow_u,
    flow_v,
    gradient_weight,
    smoothness_weight,
    epsilon,
    robust_smoothness,
    num_inner,
    num_sor,
    omega,
    coef,
    psi_s,
    active,
    prior_u,
    prior_v,
    use_prior,
):
    """One warping step: inner fixed point (lagged Ψ') with red-black block SOR.

    Minimises the linearised Eq. (6) around the flow ``(u, v)`` of the current warp, the data
    term weighted by ``data_weight`` (r(x) of Eq. 7 times the warp validity). Smoothness
    couples only mask pixels with mask pixels, so inside the mask the result is the minimiser
    of the energy restricted to the mask; ``active`` ROI pixels outside the mask receive the
    harmonic extension of the flow (pure smoothness, one-way coupling, no feedback into the
    mask within this step), and so do mask pixels without a 4-neighbour in the mask (alone,
    their data term is singular along an image edge); inactive pixels are skipped.

    Parameters
    ----------
    warped : (h, w, 6) float64
        I1, I1x, I1y, I1xx, I1xy, I1yy sampled at x + w.
    image0_x, image0_y, image0 : (h, w) float32
        Derivatives of the first image and the image itself.
    data_weight : (h, w) float64
        Local data weight in [0, 1].
    mask : (h, w) bool
        Integration domain Ω1.
    u, v : (h, w) float64
        Flow at the current warp (the linearisation point).
    flow_u, flow_v : (h + 2, w + 2) float64
        New total flow u + du, v + dv with a one-pixel border (ignored), updated in place;
        the start value is read from it.
    coef : (h, w, 9) float32
        Workspace (per pixel: four edge weights, inverse 2x2 system, right-hand side).
    psi_s : (h + 2, w + 2) float64
        Workspace for the smoothness weights Ψ2'; must be 1 where the smoothness is quadratic.
    active : (h, w) bool
        Pixels that are updated: the mask and the band of the harmonic extension around it
        (must contain the mask); the others keep their value and act as fixed boundary values
        of the extension.
    prior_u, prior_v : (h, w) float64
        With ``use_prior``, the smoothness term penalises the gradient of the flow minus this
        prior flow instead of the flow's own (``FlowConfig.smooth_about_initial``); unread
        otherwise.

    Notes
    -----
    Euler-Lagrange equations of Eq. (6) with Ψ'(s²) = 1 / (2 sqrt(s² + ε²)) (exact derivative
    of the penaliser), Ψ2' = 1 for the quadratic smoothness; the smoothness operator on an
    edge uses the mean of Ψ2' at its two pixels.
    """
    height, width = u.shape
    eps2 = epsilon * epsilon
    # coef per pixel: weights to west, east, north, south; inverse 2x2 (i11, i12, i22); rhs1, rhs2.
    for inner in range(num_inner):
        if robust_smoothness:
            for y in range(height):
                for x in range(width):
                    if not mask[y, x]:
                        continue
                    yp = y + 1
                    xp = x + 1
                    left = x > 0 and mask[y, x - 1]
                    right = x < width - 1 and mask[y, x + 1]
                    up = y > 0 and mask[y - 1, x]
                    down = y < height - 1 and mask[y + 1, x]
                    scale_x = 0.5 if (left and right) else 1.0
                    scale_y = 0.5 if (up and down) else 1.0
                    xa = xp - 1 if left else xp
                    xb = xp + 1 if right else xp
                    ya = yp - 1 if up else yp
                    yb = yp + 1 if down else yp
                    ux = scale_x * (flow_u[yp, xb] - flow_u[yp, xa])
                    vx = scale_x * (flow_v[yp, xb] - flow_v[yp, xa])
                    uy = scale_y * (flow_u[yb, xp] - flow_u[ya, xp])
                    vy = scale_y * (flow_v[yb, xp] - flow_v[ya, xp])
                    if use_prior:
                        ux -= scale_x * (prior_u[y, xb - 1] - prior_u[y, xa - 1])
                        vx -= scale_x * (prior_v[y, xb - 1] - prior_v[y, xa - 1])
                        uy -= scale_y * (prior_u[yb - 1, x] - prior_u[ya - 1, x])
                        vy -= scale_y * (prior_v[yb - 1, x] - prior_v[ya - 1, x])
                    psi_s[yp, xp] = 0.5 / np.sqrt(ux * ux + uy * uy + vx * vx + vy * vy + eps2)
        for y in range(height):
            for x in range(width):
                if not active[y, x]:
                    continue
                yp = y + 1
                xp = x + 1
                c = coef[y, x]
                isolated = mask[y, x] and not (
                    (x > 0 and mask[y, x - 1])
                    or (x < width - 1 and mask[y, x + 1])
                    or (y > 0 and mask[y - 1, x])
                    or (y < height - 1 and mask[y + 1, x])
                )
                if not mask[y, x] or isolated:
                    # Harmonic extension: unit weights to every ROI neighbour. A mask pixel without
                    # mask neighbours gets it too: its data term alone is singular along the
                    # image edges (aperture problem) and the SOR would blow it up.
                    ww = 1.0 if x > 0 else 0.0
                    we = 1.0 if x < width - 1 else 0.0
                    wn = 1.0 if y > 0 else 0.0
                    ws = 1.0 if y < height - 1 else 0.0
                    total = ww + we + wn + ws
                    c[0] = ww
                    c[1] = we
                    c[2] = wn
                    c[3] = ws
                    c[4] = 1.0 / total
                    c[5] = 0.0
                    c[6] = 1.0 / total
                    c[7] = 0.0
                    c[8] = 0.0
                    continue
                psi_here = psi_s[yp, xp]
                ww = (
                    smoothness_weight * 0.5 * (psi_here + psi_s[yp, xp - 1])
                    if (x > 0 and mask[y, x - 1])
                    else 0.0
                )
                we = (
                    smoothness_weight * 0.5 * (psi_here + psi_s[yp, xp + 1])
                    if (x < width - 1 and mask[y, x + 1])
                    else 0.0
                )
                wn = (
                    smoothness_weight * 0.5 * (psi_here + psi_s[yp - 1, xp])
                    if (y > 0 and mask[y - 1, x])
                    else 0.0
                )
                ws = (
                    smoothness_weight * 0.5 * (psi_here + psi_s[yp + 1, xp])
                    if (y < height - 1 and mask[y + 1, x])
                    else 0.0
                )
                a11 = 0.0
                a12 = 0.0
                a22 = 0.0
                b1 = 0.0
                b2 = 0.0
                r = data_weight[y, x]
                if r > 0.0:
                    du = flow_u[yp, xp] - u[y, x]
                    dv = flow_v[yp, xp] - v[y, x]
                    ix = warped[y, x, 1]
                    iy = warped[y, x, 2]
                    ixx = warped[y, x, 3]
                    ixy = warped[y, x, 4]
                    iyy = warped[y, x, 5]
                    iz = warped[y, x, 0] - image0[y, x]
                    ixz = ix - image0_x[y, x]
                    iyz = iy - image0_y[y, x]
                    # Lagged data nonlinearities Ψ'(s²) at the current increment.
                    d = iz + ix * du + iy * dv
                    gx = ixz + ixx * du + ixy * dv
                    gy = iyz + ixy * du + iyy * dv
                    psi_d = r * 0.5 / np.sqrt(d * d + eps2)
                    psi_g = r * gradient_weight * 0.5 / np.sqrt(gx * gx + gy * gy + eps2)
                    a11 = psi_d * ix * ix + psi_g * (ixx * ixx + ixy * ixy)
                    a12 = psi_d * ix * iy + psi_g * (ixx * ixy + ixy * iyy)
                    a22 = psi_d * iy * iy + psi_g * (ixy * ixy + iyy * iyy)
                    # Right-hand side for the total flow u + du (linearisation around u).
                    b1 = (
                        -(psi_d * ix * iz + psi_g * (ixx * ixz + ixy * iyz))
                        + a11 * u[y, x]
                        + a12 * v[y, x]
                    )
                    b2 = (
                        -(psi_d * iy * iz + psi_g * (ixy * ixz + iyy * iyz))
                        + a12 * u[y, x]
                        + a22 * v[y, x]
                    )
                if use_prior:
                    # smoothness of w - p: each edge adds c (p_here - p_neighbour) to the rhs
                    pu = prior_u[y, x]
                    pv = prior_v[y, x]
                    if ww > 0.0:
                        b1 += ww * (pu - prior_u[y, x - 1])
                        b2 += ww * (pv - prior_v[y, x - 1])
                    if we > 0.0:
                        b1 += we * (pu - prior_u[y, x + 1])
                        b2 += we * (pv - prior_v[y, x + 1])
                    if wn > 0.0:
                        b1 += wn * (pu - prior_u[y - 1, x])
                        b2 += wn * (pv - prior_v[y - 1, x])
                    if ws > 0.0:
                        b1 += ws * (pu - prior_u[y + 1, x])
                        b2 += ws * (pv - prior_v[y + 1, x])
                total = ww + we + wn + ws
                m11 = a11 + total
                m22 = a22 + total
                det = m11 * m22 - a12 * a12
                c[0] = ww
                c[1] = we
                c[2] = wn
                c[3] = ws
                c[7] = b1
                c[8] = b2
                if det > 1e-12 * (m11 * m22) and det > 0.0:
                    c[4] = m22 / det
                    c[5] = -a12 / det
                    c[6] = m11 / det
                else:
                    # No data and no neighbours: keep the value (identity update).
                    c[0] = 0.0
                    c[1] = 0.0
                    c[2] = 0.0
                    c[3] = 0.0
                    c[4] = 1.0
                    c[5] = 0.0
                    c[6] = 1.0
                    c[7] = flow_u[yp, xp]
                    c[8] = flow_v[yp, xp]
        # Red-black block SOR on the total flow.
        for sweep in range(num_sor):
            for colour in range(2):
                for y in range(height):
                    yp = y + 1
                    for x in range((y + colour) & 1, width, 2):
                        if not active[y, x]:
                            continue
                        xp = x + 1
                        cw = coef[y, x, 0]
                        ce = coef[y, x, 1]
                        cn = coef[y, x, 2]
                        cs = coef[y, x, 3]
                        r1 = (
                            coef[y, x, 7]
                            + cw * flow_u[yp, xp - 1]
                            + ce * flow_u[yp, xp + 1]
                            + cn * flow_u[yp - 1, xp]
                            + cs * flow_u[yp + 1, xp]
                        )
                        r2 = (
                            coef[y, x, 8]
                            + cw * flow_v[yp, xp - 1]
                            + ce * flow_v[yp, xp + 1]
                            + cn * flow_v[yp - 1, xp]
                            + cs * flow_v[yp + 1, xp]
                        )
                        i12 = coef[y, x, 5]
                        flow_u[yp, xp] += omega * (coef[y, x, 4] * r1 + i12 * r2 - flow_u[yp, xp])
                        flow_v[yp, xp] += omega * (i12 * r1 + coef[y, x, 6] * r2 - flow_v[yp, xp])


@njit(cache=True, error_model="numpy")
def energy_density(
    warped,
    valid,
    image0_x,
    image0_y,
    image0,
    mask,
    u,
    v,
    gradient_weight,
    smoothness_weight,
    epsilon,
    robust_smoothness,
    out,
):
    """Local value e(x) of the integrand of Eq. (6) at the solution, Eq. (8).

    e = Ψ(|I(x+w) − I(x)|²) + γ Ψ(|∇I(x+w) − ∇I(x)|²) + α Ψ2(|∇u|² + |∇v|²), without r(x).
    ``out`` is NaN outside the mask and +inf where x + w leaves the frame.
    """
    height, width = u.shape
    eps2 = epsilon * epsilon
    for y in range(height):
        for x in range(width):
            if not mask[y, x]:
                out[y, x] = np.nan
                continue
            if not valid[y, x]:
                out[y, x] = np.inf
                continue
            d = warped[y, x, 0] - image0[y, x]
            gx = warped[y, x, 1] - image0_x[y, x]
            gy = warped[y, x, 2] - image0_y[y, x]
            left = x > 0 and mask[y, x - 1]
            right = x < width - 1 and mask[y, x + 1]
            up = y > 0 and mask[y - 1, x]
            down = y < height - 1 and mask[y + 1, x]
            ux = 0.0
            vx = 0.0
            if left and right:
                ux = 0.5 * (u[y, x + 1] - u[y, x - 1])
                vx = 0.5 * (v[y, x + 1] - v[y, x - 1])
            elif right:
                ux = u[y, x + 1] - u[y, x]
                vx = v[y, x + 1] - v[y, x]
            elif left:
                ux = u[y, x] - u[y, x - 1]
                vx = v[y, x] - v[y, x - 1]
            uy = 0.0
            vy = 0.0
            if up and down:
                uy = 0.5 * (u[y + 1, x] - u[y - 1, x])
                vy = 0.5 * (v[y + 1, x] - v[y - 1, x])
            elif down:
                uy = u[y + 1, x] - u[y, x]
                vy = v[y + 1, x] - v[y, x]
            elif up:
                uy = u[y, x] - u[y - 1, x]
                vy = v[y, x] - v[y - 1, x]
            grad2 = ux * ux + uy * uy + vx * vx + vy * vy
            if robust_smoothness:
                smooth = np.sqrt(grad2 + eps2)
            else:
                smooth = grad2
            out[y, x] = (
                np.sqrt(d * d + eps2)
                + gradient_weight * np.sqrt(gx * gx + gy * gy + eps2)
                + smoothness_weight * smooth
            )
