"""Thin training and evaluation scripts over the library (``python -m trainers.<name>``)."""
