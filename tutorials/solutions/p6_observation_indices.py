"""P6: where the obstacle velocities and the time left live in the 2D extended observation."""

D, N_JOINTS = 2, 3


def answer() -> dict:
    # from the table in ArmReachEnv's docstring: obstacle velocities at 10d+3 .. 13d+2,
    # the share of the episode left at 13d+2n+6
    return {"obstacle_velocities": list(range(10 * D + 3, 13 * D + 3)), "time_left": 13 * D + 2 * N_JOINTS + 6,
            "size": 13 * D + 2 * N_JOINTS + 7}


def check() -> dict:
    from arl.shared.task.observation import observation_size, observation_slices

    mine = answer()
    slices = observation_slices(D, True, N_JOINTS)
    velocities = slices["obstacle_velocities"]
    assert list(range(velocities.start, velocities.stop)) == mine["obstacle_velocities"], slices
    assert slices["time_left"].start == mine["time_left"]
    assert observation_size(D, True, N_JOINTS) == mine["size"]
    return mine


if __name__ == "__main__":
    print(check())
