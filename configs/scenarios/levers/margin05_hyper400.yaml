# Levers: velocity margin 5 % and the GP's hyperparameters optimised on a seeded subset of 400 points.
solver:
  init_args: {velocity_margin: 0.05}
model:
  init_args: {hyper_points: 400}
