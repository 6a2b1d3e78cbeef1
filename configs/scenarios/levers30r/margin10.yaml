# Lever: training solves with the velocity bounds 10 % tighter (the recommended 5 % doubled; the
# learned phase's failures leave the box through a velocity bound).
solver:
  init_args: {velocity_margin: 0.10}
