"""Training side of Step2Motion Edge (torch lives only here)."""
