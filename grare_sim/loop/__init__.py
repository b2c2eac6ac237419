"""The closed loop in parts: records, grasp motion, execution, placement, the episode and PickLoop."""
