"""Tools: the `asv-envs` command (reproduce, bench), figures and rendering."""
