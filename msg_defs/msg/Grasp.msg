# One parallel-jaw grasp candidate.
#
# Grasp frame convention (the only one used in graspseg_ros):
#   origin = tool centre point (TCP), midway between the two finger pads
#   +z     = approach direction (from the gripper towards the object)
#   +y     = axis along which the jaws close
#   +x     = y cross z (right-handed)

# Stamp = time of the image the grasp was detected in; frame_id = frame that `pose` is expressed in.
std_msgs/Header header

# Pose of the grasp frame (see convention above) in header.frame_id. Position in m.
geometry_msgs/Pose pose

# Gripper opening needed for the grasp, distance between the finger pads (m).
float32 width

# Grasp quality score, 0 (worst) .. 1 (best), unitless.
float32 quality

# Instance id of the object this grasp belongs to; -1 = not assigned to any instance (the default).
int32 instance_id -1

# Image-space grasp rectangle in the image the grasp was detected in (pixel coordinates,
# u = column to the right, v = row downwards; pixel centres at integer coordinates, as in OpenCV and CameraInfo).
# Rectangle centre, column (px).
float32 center_u
# Rectangle centre, row (px).
float32 center_v
# Angle of the jaw-closing axis, measured from image +u towards +v (rad).
float32 angle
# Rectangle extent along the jaw-closing axis, i.e. the opening in the image (px).
float32 rect_width
# Rectangle extent perpendicular to the closing axis, i.e. the jaw (finger) size in the image (px).
float32 rect_height
