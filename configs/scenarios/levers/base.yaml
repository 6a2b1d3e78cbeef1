# Lever study (configs/study/levers30.yaml): the base configuration unchanged.
budget: 30
