"""Layer 1, the world: the contract a simulator stage implements, the stage registry, kinematics,
geometry and obstacle motion. Imports nothing above it; never imports torch or cvxpy."""
