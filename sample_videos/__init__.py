"""Synthetic sample clips with ground truth, and the generator that makes them (``generate.py``)."""
