"""Recognition, key frame choice, joint transfer and tracking: arrays and model objects only."""
