"""The message contract: topic names, QoS, conversions and validation."""
