# Levers: velocity margin 5 % and the pivoted-Cholesky data filter instead of QR.
solver:
  init_args: {velocity_margin: 0.05}
model:
  init_args:
    data_filter:
      class_path: approximators.PivotedCholeskyFilter
      init_args: {tol: 1.0e-9}
