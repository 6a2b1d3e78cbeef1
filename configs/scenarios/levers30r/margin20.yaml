# Lever: training solves with the velocity bounds 20 % tighter.
solver:
  init_args: {velocity_margin: 0.20}
