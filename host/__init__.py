"""slipsense.host: the CAN protocol (``protocol``: the DBC, the bus spec, frame checks), the
logger (``logger``) and the ``slipsense`` command line."""
