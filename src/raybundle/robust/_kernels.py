"""numba kernel: robust loss ρ(s) and its first two derivatives, selected by the integer id of ``loss.LOSSES``."""

import math

import numba as nb

TRIVIAL, HUBER, SOFT_L1, CAUCHY, ARCTAN, TUKEY = 0, 1, 2, 3, 4, 5


@nb.njit(cache=True, inline="always")
def loss_rho(loss_id, a, s):
    """ρ(s), ρ'(s), ρ''(s) for s = ‖r‖² ≥ 0 and scale a > 0; every loss has ρ(s) ≈ s near 0."""
    if loss_id == TRIVIAL:
        return s, 1.0, 0.0
    b = a * a
    if loss_id == HUBER:
        if s <= b:
            return s, 1.0, 0.0
        r = math.sqrt(s)
        return 2.0 * a * r - b, a / r, -0.5 * a / (s * r)
    if loss_id == SOFT_L1:
        q = 1.0 + s / b
        sq = math.sqrt(q)
        return 2.0 * b * (sq - 1.0), 1.0 / sq, -0.5 / (b * q * sq)
    if loss_id == CAUCHY:
        q = 1.0 + s / b
        return b * math.log(q), 1.0 / q, -1.0 / (b * q * q)
    if loss_id == ARCTAN:
        q = 1.0 + (s / a) * (s / a)
        return a * math.atan2(s, a), 1.0 / q, -2.0 * s / (a * a * q * q)
    # TUKEY: constant beyond a, so gross outliers stop pulling altogether.
    if s <= b:
        q = 1.0 - s / b
        return b / 3.0 * (1.0 - q * q * q), q * q, -2.0 * q / b
    return b / 3.0, 0.0, 0.0
