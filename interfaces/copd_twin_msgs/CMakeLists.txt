cmake_minimum_required(VERSION 3.16)
project(copd_twin_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

# The .msg files live at the top of the repository (../../msg), shared with the
# Python package and with rosbags-based tools. rosidl accepts "<abs base>:<relative path>"
# tuples; the relative part must keep the msg/ folder so the files are typed as messages.
get_filename_component(COPD_TWIN_MSG_BASE "${CMAKE_CURRENT_SOURCE_DIR}/../.." ABSOLUTE)
file(GLOB _msg_files RELATIVE "${COPD_TWIN_MSG_BASE}" CONFIGURE_DEPENDS "${COPD_TWIN_MSG_BASE}/msg/*.msg")
list(SORT _msg_files)
if(NOT _msg_files)
  message(FATAL_ERROR "no .msg files found in ${COPD_TWIN_MSG_BASE}/msg")
endif()
set(_interfaces "")
foreach(_f ${_msg_files})
  list(APPEND _interfaces "${COPD_TWIN_MSG_BASE}:${_f}")
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  ${_interfaces}
  DEPENDENCIES builtin_interfaces std_msgs
)

# ROS 2 wheels from PyPI: the exported targets of their message packages (builtin_interfaces,
# std_msgs, ...) carry the include path of the machine that built the wheels
# (/opt/python/cp3XX-cp3XX/include/python3.X), which makes CMake's generate step fail.
# Drop such paths when they do not exist here and use this interpreter's headers instead.
# In an ordinary ROS 2 installation no target has such a path and this does nothing.
function(copd_twin_msgs_strip_foreign_include_dirs)
  get_property(_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(_t ${_targets})
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    set(_changed FALSE)
    foreach(_d ${_dirs})
      if(_d MATCHES "^/opt/python/" AND NOT EXISTS "${_d}")
        set(_changed TRUE)
      else()
        list(APPEND _kept "${_d}")
      endif()
    endforeach()
    if(_changed)
      list(APPEND _kept ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
      list(REMOVE_DUPLICATES _kept)
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endforeach()
endfunction()
copd_twin_msgs_strip_foreign_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
