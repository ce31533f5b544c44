topic_monitor:
  ros__parameters:
    # Monitor the topics whose names match this regular expression.
    topic_regex: '^/(stereo|weeds|detections|laser|ground_truth)'
    # Seconds between printed reports.
    report_period: 2.0
