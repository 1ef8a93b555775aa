"""P4: the Riccati terminal weight of eq. (7) for one axis of a single integrator."""

import math

Q, R, DT = 5.0, 0.2, 0.1


def answer() -> dict:
    # P = P - P^2 dt^2 / (r + dt^2 P) + q  <=>  dt^2 P^2 - q dt^2 P - q r = 0; the positive root
    a, b, c = DT ** 2, -Q * DT ** 2, -Q * R
    p = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    # as r -> 0 the root tends to q: with free control the cost-to-go is only the next stage cost
    p_small_r = (Q * DT ** 2 + math.sqrt(Q ** 2 * DT ** 4 + 4 * DT ** 2 * Q * 1e-9)) / (2 * DT ** 2)
    return {"P": p, "P_as_r_goes_to_0": p_small_r}


def check() -> dict:
    import control
    import numpy as np
    from arl.shared.control.mpc_model import riccati_terminal_weight

    mine = answer()
    dare = float(np.asarray(control.dare(np.eye(1), DT * np.eye(1), Q * np.eye(1), R * np.eye(1))[0])[0, 0])
    toolkit = float(riccati_terminal_weight(np.eye(1), DT * np.eye(1), Q * np.eye(1), R * np.eye(1))[0, 0])
    assert abs(mine["P"] - dare) < 1e-9 and abs(mine["P"] - toolkit) < 1e-9, (mine, dare, toolkit)
    assert abs(mine["P_as_r_goes_to_0"] - Q) < 1e-3
    return mine


if __name__ == "__main__":
    print(check())
