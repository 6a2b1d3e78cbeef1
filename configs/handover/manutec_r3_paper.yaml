# The paper's hand-over for the Manutec r3 (Sec. III-C): LQR weights (Q_i on the three
# joint-position integrals) and the hand-over / PI-region radii.
Q_x: [80.0, 350.0, 100.0, 0.0, 0.0, 0.0]
Q_u: [1.0, 1.0, 1.0]
Q_i: [10.0, 4500.0, 800.0]
c_in: 0.15
c_out: 0.6
exit_distance: state
on_exit: fail
