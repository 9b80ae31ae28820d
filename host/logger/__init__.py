"""The bus logger: recording, reading and decoding logs, live view and the run plot."""
