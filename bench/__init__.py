"""slipsense benchmarks: `python -m bench` runs them all (make bench)."""
