# A faster integral action than the paper's (issue 26's hand-over lever): the paper's Q_x and Q_u,
# Q_i ten times the paper's.  The closed loop's slowest pole moves from -0.35 1/s (paper) to
# -1.12 1/s, so reaching 1e-3 after the switch takes about 4-5 s instead of 9-10 s (the 10 s
# horizon of the reach evaluation cuts the paper's design off at 1.0-1.3e-3 for some starts).
# The exit is measured on the joints (the state-norm exit fails every run).
Q_x: [80.0, 350.0, 100.0, 0.0, 0.0, 0.0]
Q_u: [1.0, 1.0, 1.0]
Q_i: [100.0, 45000.0, 8000.0]
c_in: 0.15
c_out: 0.6
exit_distance: joints
on_exit: fail
