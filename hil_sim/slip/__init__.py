"""The damped SLIP model: the stride map (reference and batch integrators), rollouts, the contact
sensor, the dead-beat solver and the test controller. Depends on nothing else in slipsense."""
