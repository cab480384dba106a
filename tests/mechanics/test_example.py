"""The README example runs and predicts a spin near v/R."""

from __future__ import annotations

import re

from qproll.examples import cylinder_on_support


def test_cylinder_on_support_example(capsys):
    cylinder_on_support.main()
    out = capsys.readouterr().out
    spin = float(re.search(r"spin ζ = ([-\d.]+)", out).group(1))
    v_over_R = cylinder_on_support.V_M_S / cylinder_on_support.RADIUS_M
    assert v_over_R < spin < 1.1 * v_over_R, out
