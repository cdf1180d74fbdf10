"""The shipped robot description files (robots/*.toml; see orchestrator.cdpr.robot_file)."""
