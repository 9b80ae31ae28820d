"""`slipsense report`: the paper's evaluations and the ablations, one module per evaluation.

run.run_report regenerates every figure (docs/figures/*.png) and the tables of docs/results.md.
"""
