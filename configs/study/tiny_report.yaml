# Report of configs/study/tiny.yaml.
study: runs/study_tiny
figures:
  - kind: fig2
    name: fig2_scenarios
    evaluation: distance_groups
    cells: {full: full__gp__seed0, noSim: noSim__gp__seed0}
  - kind: fig3
    name: fig3_approximators
    cells:
      gp: [full__gp__seed0, distance_groups]
      mc_dropout: [full__mc_dropout__seed0, distance_groups]
comparisons: [distance_groups]
