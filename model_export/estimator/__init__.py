"""The estimator: features, the dataset from SLIP rollouts, training, model cards, the inversion
baseline and the float estimate."""
