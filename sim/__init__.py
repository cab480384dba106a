"""Simulated plant: MuJoCo hand with compliant Visiflex-style fingertips.

``sim.build.build_model(task)`` composes the MuJoCo model; ``sim.plant.SimPlant(task)`` is the
:class:`qproll.control.plant.Plant` on top of it (sensor models from ``sim.sensors``).
"""
