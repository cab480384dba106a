"""Small runnable examples of the mechanics core (``python -m qproll.examples.<name>``)."""
