"""The audit by simulation and the formal verifier."""
