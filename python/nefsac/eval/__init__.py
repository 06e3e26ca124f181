"""Evaluation: pose-error metrics and AUC (``metrics``), estimator configurations and their runs (``methods``),
peer estimator wrappers (``peers``), reports (``report``), correspondence sets (``sets``)."""
