"""Closed-loop simulation: the plant (eq. 9/19, RK4), the world of many robots, the links between
them, sensors, the run itself, its metrics and its size budget."""
