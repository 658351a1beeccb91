"""Task layer: scenarios (graph, path, formation, obstacles, radii), guidance, observation, reward, safety."""
