"""Task files: the schema (:mod:`.schema`), loading with line numbers (:mod:`.loading`), the task's
mechanics objects (:mod:`.model`), the initial-grasp inverse kinematics (:mod:`.initial_grasp`), and the
checks beyond the schema (:mod:`.physical` without the hand model, :mod:`.feasibility` with it). Nothing
is imported here: loading a task needs neither Pinocchio nor MuJoCo."""
