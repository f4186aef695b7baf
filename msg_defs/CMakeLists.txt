cmake_minimum_required(VERSION 3.16)
project(snake_glider_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ChainState.msg"
  "msg/HeadingStatus.msg"
  "msg/JointCommand.msg"
  "srv/Reset.srv"
  "srv/StartGust.srv"
  "srv/Step.srv"
  DEPENDENCIES std_msgs geometry_msgs
)

# The PyPI wheels of ROS 2 export the include paths of their build host
# (/opt/python/cp3XY-...); point those imported targets at this machine's Python and NumPy
# (shared/ROS_ENV.md). A no-op with a regular ROS 2 install.
find_package(Python3 COMPONENTS Interpreter Development NumPy)
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  get_target_property(_inc ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_inc AND "${_inc}" MATCHES "/opt/python/cp3")
    set(_fixed "")
    foreach(_dir IN LISTS _inc)
      if(NOT "${_dir}" MATCHES "^/opt/python/cp3")
        list(APPEND _fixed "${_dir}")
      endif()
    endforeach()
    list(APPEND _fixed ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
