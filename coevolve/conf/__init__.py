"""The Hydra config groups (a package, so an installed coevolve carries them: pkg://coevolve.conf)."""
