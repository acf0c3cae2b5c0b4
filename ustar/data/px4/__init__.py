"""PX4 ULog real-flight data (SPEC §5): converter, ULog fixture writer and fixtures."""

from ustar.data.px4.convert import ConversionError, convert_dataset, convert_log, find_logs

__all__ = ["ConversionError", "convert_dataset", "convert_log", "find_logs"]
