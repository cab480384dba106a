"""The controller: the plant interface, hand kinematics, sensing, the desired motion, the per-tick QP
(:mod:`qproll.control.qp`), ruckig smoothing, and the controllers (QP and the paper's baseline)."""
