"""Layer 3a, control: the options (macro-actions), the MPC (eq. 7), the hybrid switching rule and
the baseline controllers, with the controller registry. Never imports torch."""
