# All segmented object instances of one image, each with its grasps.

# Stamp = time of the source image; frame_id = frame of ObjectGrasps.centroid.
std_msgs/Header header

# One entry per object instance.
ObjectGrasps[] objects
