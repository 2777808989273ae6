"""Pick and pick-conditioned place over rendered views (MIRA policy)."""
