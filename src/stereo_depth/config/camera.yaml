oak_camera:
  ros__parameters:
    # Device to open: mxid, name or IP address; '' = the first one found.
    device_id: ''
    # How long to search for the device before giving up (ms); DEPTHAI_SEARCH_TIMEOUT, when set, takes precedence.
    search_timeout_ms: 2000
    # Sensor and output size of both cameras: 1280x800 or 640x400.
    resolution: 1280x800
    # Frame rate of the synchronised pair (frames/s), 1-60.
    fps: 30.0
    # Automatic exposure; false uses exposure_us and iso.
    auto_exposure: true
    # Manual exposure time (microseconds, 20-33000), when auto_exposure is false.
    exposure_us: 8000
    # Manual sensitivity (ISO, 100-1600), when auto_exposure is false.
    iso: 400
    # Colour pair (rgb8, the detector's input): the cameras' raw NV12 frames, rectified on the host with
    # maps built once from the device's calibration. false: the device-rectified grey pair (mono8).
    # Same geometry and CameraInfo either way.
    colour: true
    # Also publish the device's own SGBM disparity on stereo/device_disparity, for comparison (with colour,
    # the device's stereo engine is fed a second, grey output of the same two cameras: more device work).
    publish_device_disparity: false
    # frame_id of the left images and camera info.
    left_frame_id: oak_left_camera_optical_frame
    # frame_id of the right images and camera info.
    right_frame_id: oak_right_camera_optical_frame
