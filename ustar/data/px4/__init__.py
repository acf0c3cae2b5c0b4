"""PX4 ULog real-flight data (SPEC §5): converter, ULog fixture writer and fixtures.

One module per step: `ulog` (file structure, topics, instances), `actuators` (servo and
motor channels -> controls), `resample` (clocks, the common 50 Hz grid), `segments`
(usable ticks, runs, ustar channels) and `convert` (the order of the steps, the dataset
and its manifest). `fixtures` and `ulog_writer` write PX4 logs for tests and benchmarks.
"""

from ustar.data.px4.convert import ConversionError, convert_dataset, convert_log, find_logs

__all__ = ["ConversionError", "convert_dataset", "convert_log", "find_logs"]
