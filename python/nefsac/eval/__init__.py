"""Evaluation: pose-error metrics and AUC (``metrics``), peer estimator wrappers (``peers``), reports (``report``)."""
