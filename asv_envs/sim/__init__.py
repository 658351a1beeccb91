"""The batched task simulator: core physics, the reference law and the task, stepped in one compiled call."""
