"""Tools that attack or shape a mission from outside it: an attacker program, a network lab."""
