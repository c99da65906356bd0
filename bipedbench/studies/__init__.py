"""Studies built on the engines, scenarios and the orbit analysis: tuning, sweeps, stability
basins and the compass-gait validation."""
