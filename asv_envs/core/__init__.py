"""Core layer: the batched physics of the fleet (CyberShip II dynamics, RK4), disturbances, kinematics.

Knows nothing of tasks, rewards or Gymnasium.
"""
