# The paper's study (Sec. III) and the approximator comparison it leaves open.
#   torchtraj testset --config configs/testsets/distance_groups.yaml
#   torchtraj testset --config configs/testsets/previous_work.yaml
#   torchtraj study --config configs/study/paper.yaml      (resumable: run it again to continue)
#   torchtraj report --config configs/study/paper_report.yaml
out: results/paper
base_configs:
  gp: configs/manutec_r3_gp.yaml
  mc_dropout: configs/manutec_r3_mc_dropout.yaml
  ensemble: configs/manutec_r3_ensemble.yaml
scenarios:
  full: configs/scenarios/full.yaml
  noAdj: configs/scenarios/noAdj.yaml
  noSens: configs/scenarios/noSens.yaml
  noSim: configs/scenarios/noSim.yaml
  noHalt: configs/scenarios/noHalt.yaml
  previous: configs/scenarios/previous.yaml
  full_c: configs/scenarios/adjoint_components/full.yaml        # adjoint on co-state components
  noSens_c: configs/scenarios/adjoint_components/noSens.yaml
  noSim_c: configs/scenarios/adjoint_components/noSim.yaml
  noHalt_c: configs/scenarios/adjoint_components/noHalt.yaml
grid:
  # Sec. III-A: the five scenarios on the distance-group set
  - {scenarios: [full, noAdj, noSens, noSim, noHalt], approximators: [gp], seeds: [0], evaluations: [distance_groups]}
  # the same with the adjoint strategy on co-state components (the norm has no interior peak here)
  - {scenarios: [full_c, noSens_c, noSim_c, noHalt_c], approximators: [gp], seeds: [0], evaluations: [distance_groups]}
  # Sec. III-B / III-C: previous work, full, and full with the LQR-PI hand-over on the previous-work set
  - {scenarios: [previous], approximators: [gp], seeds: [0], evaluations: [previous_work]}
  - {scenarios: [full], approximators: [gp], seeds: [0],
     evaluations: [previous_work, previous_work_lqr, previous_work_lqr_joints]}
  # the comparison the paper leaves open: three approximators, three seeds
  - {scenarios: [full], approximators: [gp, mc_dropout, ensemble], seeds: [0, 1, 2], evaluations: [distance_groups]}
evaluations:
  distance_groups:          # Sec. III-A: no hand-over
    testset: data/cache/testsets/distance_groups
  previous_work:            # Sec. III-B: no hand-over
    testset: data/cache/testsets/previous_work
  previous_work_lqr:        # Sec. III-C: hand-over, exit rule as specified (||x - x_goal|| > c_out)
    testset: data/cache/testsets/previous_work
    handover: true
    handover_settings: configs/handover/manutec_r3_paper.yaml   # also for runs whose run.json predates it
  previous_work_lqr_joints: # Sec. III-C variant: exit measured on the joint positions
    testset: data/cache/testsets/previous_work
    handover: true
    handover_settings: configs/handover/manutec_r3_paper.yaml
    exit_distance: joints
executor: process
workers: 2
