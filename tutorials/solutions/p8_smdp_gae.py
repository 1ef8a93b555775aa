"""P8: SMDP GAE over three macro-actions against flat GAE that ignores their durations."""

R = (2.0, -1.0, 1.5)
TAUS = (5, 1, 3)
VALUES = (1.0, 0.5, 1.2)
LAST_VALUE, GAMMA, LAM = 0.8, 0.95, 0.9


def backward(taus) -> list[float]:
    advantages, following = [0.0] * 3, 0.0
    for k in reversed(range(3)):
        v_next = LAST_VALUE if k == 2 else VALUES[k + 1]
        delta = R[k] + GAMMA ** taus[k] * v_next - VALUES[k]
        following = delta + (GAMMA * LAM) ** taus[k] * following
        advantages[k] = following
    return advantages


def answer() -> dict:
    smdp, flat = backward(TAUS), backward((1, 1, 1))
    most = max(range(3), key=lambda k: abs(smdp[k] - flat[k]))
    # the 5-step decision: flat GAE discounts what follows it by gamma once instead of gamma^5
    return {"smdp": smdp, "flat": flat, "most_different": most}


def check() -> dict:
    import numpy as np
    from arl.shared.rl.ppo import gae
    from arl.shared.rl.smdp import smdp_gae

    mine = answer()
    args = (np.array(R), np.array(VALUES), np.zeros(3))
    smdp, _ = smdp_gae(*args, np.array(TAUS, dtype=float), np.array(LAST_VALUE), GAMMA, LAM)
    flat, _ = gae(*args, np.array(LAST_VALUE), GAMMA, LAM)
    assert np.allclose(mine["smdp"], smdp, atol=1e-12) and np.allclose(mine["flat"], flat, atol=1e-12)
    assert mine["most_different"] == 0
    return mine


if __name__ == "__main__":
    print(check())
