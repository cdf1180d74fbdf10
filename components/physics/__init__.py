"""Pure physics of the 3-cable CDPR: numpy functions with no FMI in them."""
