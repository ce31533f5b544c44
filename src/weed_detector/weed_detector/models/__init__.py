from weed_detector.models.baselines import BUILDERS as BASELINES, BaselineConfig, BaselineDetector, baseline
from weed_detector.models.yolo import (WEED_CLASSES, Detector, DetectorConfig, ablation_config, mcs_yolov8,
                                       yolov8n)

__all__ = ['BASELINES', 'WEED_CLASSES', 'BaselineConfig', 'BaselineDetector', 'Detector', 'DetectorConfig',
           'ablation_config', 'baseline', 'mcs_yolov8', 'yolov8n']
