"""The four levels of the comparison: L1 (static: one state, both models), L2 (open
loop: the same torques on both plants), L3 (closed loop: the controller on both plants), L4
(the paper's claims on each run)."""
