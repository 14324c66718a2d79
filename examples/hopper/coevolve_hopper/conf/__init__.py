"""Config group files of the Hopper plugin (entry point coevolve.conf: hopper)."""
