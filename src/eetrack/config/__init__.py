"""The run configuration: the TOML file of a run, read back into the components' configs."""
