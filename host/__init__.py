"""slipsense host side: the CAN protocol (the DBC), the logger and the command-line tool."""
