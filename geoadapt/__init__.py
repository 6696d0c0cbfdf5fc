"""Shared infrastructure used by both daemons and the tools: configuration schema and loader,
link codecs, telemetry types. Nothing here knows about control laws or dynamics."""

__version__ = "0.1.0"
