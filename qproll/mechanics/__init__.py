"""The mechanics of compliant rolling: Lie groups, surfaces, contact kinematics, the flexure law, the grasp
state, the rate equations (Eq. 1), static equilibrium. numpy only."""
