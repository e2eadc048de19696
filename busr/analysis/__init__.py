"""Analyses over many runs or over the parameters: fixed-point ranges, delay margins, the comms
sweep."""
