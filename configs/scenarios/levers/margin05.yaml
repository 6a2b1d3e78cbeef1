# Lever: training solves with the velocity bounds 5 % tighter (Transcription(velocity_margin=0.05)).
solver:
  init_args: {velocity_margin: 0.05}
