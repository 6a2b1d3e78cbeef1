# Lever study at 30 trajectories on the recommended configuration (configs/study/levers30r.yaml):
# the recommended fast configuration unchanged.
budget: 30
