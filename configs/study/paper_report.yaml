# Figures and tables of configs/study/paper.yaml (written into results/paper/).
study: results/paper
figures:
  - kind: fig2
    name: fig2_scenarios
    evaluation: distance_groups
    cells: {full: full__gp__seed0, noAdj: noAdj__gp__seed0, noSens: noSens__gp__seed0,
            noSim: noSim__gp__seed0, noHalt: noHalt__gp__seed0}
  - kind: fig2
    name: fig2_scenarios_adjoint_components
    evaluation: distance_groups
    cells: {full: full_c__gp__seed0, noAdj: noAdj__gp__seed0, noSens: noSens_c__gp__seed0,
            noSim: noSim_c__gp__seed0, noHalt: noHalt_c__gp__seed0}
  - kind: fig3
    name: fig3_previous_gp_lqr
    cells:
      Previous: [previous__gp__seed0, previous_work]
      GP: [full__gp__seed0, previous_work]
      GP+LQR: [full__gp__seed0, previous_work_lqr]
      GP+LQR (joint exit): [full__gp__seed0, previous_work_lqr_joints]
  - kind: fig2
    name: fig2_approximators
    evaluation: distance_groups
    cells: {GP: full__gp__seed0, MC dropout: full__mc_dropout__seed0, ensemble: full__ensemble__seed0}
comparisons: [distance_groups]
