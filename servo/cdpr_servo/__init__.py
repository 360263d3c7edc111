"""cdpr_servo: robot model, sagging-cable kinematics (D_a), PBVS and closed-loop simulation."""
