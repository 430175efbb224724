# One segmented object instance with its grasp candidates.

# Instance id (matches Grasp.instance_id of the grasps below).
int32 instance_id

# Bounding box of the instance mask in the source image (px).
sensor_msgs/RegionOfInterest bbox

# Centroid of the object's 3-D points in the header frame of the enclosing ObjectGraspsArray (m).
geometry_msgs/Point centroid

# Number of pixels in the instance mask (px).
uint32 pixel_count

# Grasp candidates for this object, best first (highest quality at index 0).
Grasp[] grasps
