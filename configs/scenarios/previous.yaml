# Scenario "previous" (reference [1], paper Sec. III-B): the adjoint strategy only, the distance
# filter of eq. 10 instead of QR, and 9 short trajectories starting near the goal (taking turns
# with the adjoint strategy until used up; they count towards the budget of 30).
#   torchtraj fit --config configs/manutec_r3_gp.yaml --config configs/scenarios/previous.yaml
strategies:
  - class_path: torchtraj.strategies.GoalBallStrategy
    init_args: {count: 9, radius: 0.05}
  - class_path: torchtraj.strategies.AdjointStrategy
    init_args: {mu: 0.1, signal: components}   # the norm rule finds no peak on the Manutec r3
data_filter:
  class_path: approximators.DistanceFilter
  init_args: {min_distance: 0.05}
