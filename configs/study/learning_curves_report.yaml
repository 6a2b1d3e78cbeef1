# Figures and tables of configs/study/learning_curves.yaml (written into results/curves/).
study: results/curves
figures:
  - kind: curves
    name: learning_curves_success
    evaluation: distance_groups
    metric: success
    title: "success (d < 0.15) on the 300 distance-group starts"
  - kind: curves
    name: learning_curves_reached
    evaluation: previous_work_lqr_joints
    metric: reached
    title: "reached 1e-3 with the LQR-PI hand-over, 200 previous-work starts"
