"""The version of data_synth, in its own module so that data_synth.build can read it at import time."""

__version__ = "0.4.0"
