"""corridornav.sim - the world around the robot: maps, sensors, plant, closed-loop runs, pictures.

Layer 3 (imports analysis and design only).
"""

__all__: list[str] = []
