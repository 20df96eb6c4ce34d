"""fj_control: robust input modification for flexible-joint robots."""
