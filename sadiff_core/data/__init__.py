"""Demonstrations and the flow dataset: recording oracle demos, the zarr store, generation,
the oracle benchmark and the LK-vs-ground-truth evaluation (``sadiff-data`` commands)."""

from sadiff_core.data.demo import Demo, DemoConfig, DemoError, DemoRecorder, OracleFailure, record_demo

__all__ = ["Demo", "DemoConfig", "DemoError", "DemoRecorder", "OracleFailure", "record_demo"]
