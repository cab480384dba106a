"""Simulated plant: MuJoCo hand with compliant Visiflex-style fingertips."""
