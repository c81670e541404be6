"""Rigid-body simulation of the held object: one interface, several backends."""

from forceopt.sim.base import N_CONTACTS, STATE_DIM, CompatConfig, SimConfig, Simulator

__all__ = ["N_CONTACTS", "STATE_DIM", "CompatConfig", "SimConfig", "Simulator"]
