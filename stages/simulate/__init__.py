"""The physics simulator (paper sections 3-5)."""
