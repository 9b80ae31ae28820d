"""slipsense.model_export: the estimator (``estimator``), its fixed-point export to the firmware
(``fixedpoint``) and the paper's evaluations (``report``)."""
