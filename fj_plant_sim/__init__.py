"""The simulated robot: elastic joints stepped exactly inside each control period."""
