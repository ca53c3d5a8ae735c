"""Batched Crazyflie CF2X simulator: parameters, rigid-body dynamics, the DSL velocity PID, the stepper."""

from asgard.sim.params import QuadrotorParams
from asgard.sim.simulator import SimConfig, Simulator
from asgard.sim.state import SimState

__all__ = ["QuadrotorParams", "SimConfig", "SimState", "Simulator"]
