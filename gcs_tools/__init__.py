"""Ground tools: offboard client, telemetry tools, scenario runner, in-process simulation."""
