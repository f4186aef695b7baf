# The PyPI wheels of ROS 2 export the include paths of their build host
# (/opt/python/cp3XY-...); point those imported targets at this machine's Python and NumPy
# (docs: the venv of PyPI wheels). A no-op with a regular ROS 2 install.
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
