"""slipsense.hil_sim: the SLIP physics (``slip``) and the SIL harness that plays it on the bus
(``sil``)."""
