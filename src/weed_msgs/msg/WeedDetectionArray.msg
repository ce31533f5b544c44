# All weeds detected in one left rectified image.
# header.stamp: the capture stamp of that image, unchanged; header.frame_id: its optical frame.
std_msgs/Header header

# Size of the image the boxes refer to, pixels.
uint32 image_width
uint32 image_height

# The detections, in no particular order.
WeedDetection[] detections
