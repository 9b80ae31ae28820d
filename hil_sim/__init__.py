"""slipsense hil_sim: the damped SLIP model, the contact sensor, the dead-beat solver, the test
controller and the SIL robot process."""
