"""The software-in-the-loop harness: the SLIP robot on a CAN bus against the firmware node, its
scenarios, fault injection, the node process, the recorder and the run summary."""
