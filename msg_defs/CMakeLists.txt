cmake_minimum_required(VERSION 3.20)
project(graspseg_interfaces NONE)
# C is needed for the generated type support; C++ for the C++ type support.
enable_language(C CXX)

if(NOT CMAKE_C_STANDARD)
  set(CMAKE_C_STANDARD 99)
endif()
if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(action_msgs REQUIRED)
find_package(service_msgs REQUIRED)

set(GRASPSEG_INTERFACE_FILES
  "msg/Grasp.msg"
  "msg/GraspArray.msg"
  "msg/ObjectGrasps.msg"
  "msg/ObjectGraspsArray.msg"
  "msg/GripperCommand.msg"
  "msg/GripperState.msg"
  "msg/SimObject.msg"
  "msg/SimObjectArray.msg"
  "srv/ResetScene.srv"
  "srv/SegmentDepth.srv"
  "action/ExecuteGrasp.action"
  "action/MoveCamera.action"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${GRASPSEG_INTERFACE_FILES}
  DEPENDENCIES std_msgs geometry_msgs sensor_msgs action_msgs service_msgs
)

# --- Fix for interfaces installed from the PyPI wheels -----------------------
# The wheels' exported <pkg>__rosidl_generator_py targets carry the Python and
# NumPy include dirs of the machine that built them (…/opt/python/cp311-cp311/…),
# which do not exist here; CMake then refuses to generate ("includes
# non-existent path"). Point those imported targets at this interpreter's
# include dirs instead. A no-op for a regular ROS install.
option(GRASPSEG_FIX_WHEEL_PY_INCLUDES
  "Rewrite foreign opt/python/ include dirs of imported rosidl_generator_py targets" ON)
if(GRASPSEG_FIX_WHEEL_PY_INCLUDES)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  get_directory_property(_graspseg_imported IMPORTED_TARGETS)
  set(_graspseg_fixed "")
  foreach(_tgt IN LISTS _graspseg_imported)
    get_target_property(_inc "${_tgt}" INTERFACE_INCLUDE_DIRECTORIES)
    if(_inc AND "${_inc}" MATCHES "/opt/python/")
      set(_new_inc "")
      foreach(_dir IN LISTS _inc)
        if(NOT "${_dir}" MATCHES "/opt/python/")
          list(APPEND _new_inc "${_dir}")
        endif()
      endforeach()
      list(APPEND _new_inc ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
      list(REMOVE_DUPLICATES _new_inc)
      set_target_properties("${_tgt}" PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new_inc}")
      list(APPEND _graspseg_fixed "${_tgt}")
    endif()
  endforeach()
  list(LENGTH _graspseg_fixed _graspseg_nfixed)
  message(STATUS "graspseg_interfaces: rewrote Python include dirs of ${_graspseg_nfixed} imported target(s)")
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
