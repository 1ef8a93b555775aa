"""Layer 2, the task: the reaching env, its observation (the paper's state vector), the reward
(eq. 8), scenarios, seeded suites and the curriculum. Built on :mod:`arl.shared.world`; never imports torch."""
