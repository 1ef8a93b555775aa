"""P7: eq. (7) for one joint and a horizon of one step, minimised by hand."""

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tutorials/: by_hand.py

ANGLE, LENGTH, REFERENCE, PREVIOUS = 0.8, 0.5, (0.25, 0.45), 0.2


def answer() -> dict:
    from arl.shared.control.config import ArmMPCConfig
    from arl.shared.control.mpc_model import speed_polytope

    cfg = ArmMPCConfig()
    dt, q, r, w_s = cfg.dt, cfg.q_track, cfg.joint_effort, cfg.joint_smooth
    p_h = (q * dt ** 2 + math.sqrt(q ** 2 * dt ** 4 + 4 * dt ** 2 * q * r)) / (2 * dt ** 2)   # P4's formula
    j = (-LENGTH * math.sin(ANGLE), LENGTH * math.cos(ANGLE))
    ee = (LENGTH * math.cos(ANGLE), LENGTH * math.sin(ANGLE))
    e = (REFERENCE[0] - ee[0], REFERENCE[1] - ee[1])
    # f(u) = P_H ||dt j u - e||^2 + w_e u^2 + w_s (u - u_prev)^2, f'(u) = 0:
    u = (p_h * dt * (j[0] * e[0] + j[1] * e[1]) + w_s * PREVIOUS) / (p_h * dt ** 2 * (j[0] ** 2 + j[1] ** 2) + r + w_s)
    rows = speed_polytope(2, cfg.speed_constraint) @ list(j)
    bound = min(1.0, cfg.speed_limit / float(max(abs(rows))))
    return {"P_H": p_h, "unconstrained": u, "bound": bound, "rate": max(-bound, min(bound, u))}


def check() -> dict:
    from dataclasses import replace

    from arl.shared.control.config import ArmMPCConfig
    from by_hand import OneLinkProblem, one_link_mpc_toolkit

    mine = answer()
    tight = replace(ArmMPCConfig(), solver_options={"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000})
    toolkit = one_link_mpc_toolkit(OneLinkProblem(angle=ANGLE, length=LENGTH, reference=REFERENCE,
                                                  previous_rate=PREVIOUS), tight)
    assert abs(mine["rate"] - toolkit) < 1e-6, (mine, toolkit)
    return mine


if __name__ == "__main__":
    print(check())
