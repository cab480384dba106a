"""Side-by-side comparison of controllers on stress scenarios, closed loop in simulation.

A **scenario** (:mod:`.scenarios`) is a named set of overrides of the task file in the override path
language of :mod:`qproll.task.overrides`. Scenarios are listed in YAML files,
``problems/compare/<task>.yaml``:

.. code-block:: yaml

    scenarios:
      - name: low_friction
        description: plant friction 0.3 while the controller assumes 0.8
        overrides: {object.friction: 0.3, "hand.fingers[*].fingertip.friction": 0.3}

:func:`compare` (:mod:`.pipeline`) runs every (scenario × controller × seed) closed loop on the simulated
plant with its sensor noise on (seeded by ``plant.seed``), built and run as ``qproll run`` builds and runs
it (:mod:`qproll.apps.build`, :mod:`qproll.apps.run`), and returns one record per run: the run summary plus
a short diagnosis of how a lost grasp was lost (:mod:`.diagnosis`). :func:`aggregate` (:mod:`.report`)
reduces them per (scenario, controller). :func:`main` (:mod:`.cli`) is the command line, ``qproll compare``
(or ``python -m qproll.apps.compare``): a Markdown table on stdout, ``compare.json`` and ``compare.md`` in
``--out``.

``sim`` is imported by the run builder only (the dependency arrow stays sim → qproll).
"""

from qproll.apps.compare.cli import main
from qproll.apps.compare.pipeline import compare, run_one
from qproll.apps.compare.report import aggregate, markdown_table
from qproll.apps.compare.scenarios import (
    CONTROLLERS,
    Scenario,
    default_scenario_file,
    load_scenarios,
    scenario_task,
)

__all__ = [
    "CONTROLLERS",
    "Scenario",
    "aggregate",
    "compare",
    "default_scenario_file",
    "load_scenarios",
    "main",
    "markdown_table",
    "run_one",
    "scenario_task",
]
