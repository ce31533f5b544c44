"""The weed_detector package: MCS-YOLOv8 and YOLOv8n in plain torch.

Models first; training, evaluation, export and the detector node build on them.
"""
