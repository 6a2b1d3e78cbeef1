# Lever: 80 instead of 40 data points per trajectory (the budget counts solves, not points; the
# hyperparameters stay fitted on a seeded subset of 400 points).
points_per_trajectory: 80
