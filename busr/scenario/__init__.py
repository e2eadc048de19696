"""Scenarios: the TOML schema, its parsing and checks, graph analysis, the typed robot
parameters, leader trajectories, injected faults, the link model's tables and the shipped files
(busr/scenarios/)."""
