cmake_minimum_required(VERSION 3.21)  # 3.21: the IMPORTED_TARGETS directory property below
project(nsb_transport_msgs)

# Without a ROS install (the PyPI wheels of ROS 2 Jazzy in a venv, scripts/env.sh): the wheels
# live under the interpreter's prefix, which must be on CMAKE_PREFIX_PATH and, for the rosidl
# generators at configure time, on AMENT_PREFIX_PATH. A sourced ROS install sets both already.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
if(NOT DEFINED ENV{AMENT_PREFIX_PATH} OR "$ENV{AMENT_PREFIX_PATH}" STREQUAL "")
  execute_process(
    COMMAND "${Python3_EXECUTABLE}" -c "import sys; print(sys.prefix)"
    OUTPUT_VARIABLE NSB_WHEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE)
  if(EXISTS "${NSB_WHEEL_PREFIX}/share/rosidl_default_generators")
    list(APPEND CMAKE_PREFIX_PATH "${NSB_WHEEL_PREFIX}")
    set(ENV{AMENT_PREFIX_PATH} "${NSB_WHEEL_PREFIX}")
  endif()
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ActuatorCommand.msg"
  "msg/CableForce.msg"
  "msg/ControllerStatus.msg"
  "msg/LockstepTick.msg"
  "msg/VehicleState.msg"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# Bug of the wheels: their exported *__rosidl_generator_py targets carry the include directories
# of the interpreter they were built with (/opt/python/cp311-cp311/...), absent here, and CMake's
# generate step rejects non-existent include paths. Keep the existing ones and add this
# interpreter's Python and NumPy headers. Done whether or not AMENT_PREFIX_PATH was set (colcon
# sets it also over the wheels); a real ROS install has no such paths, so nothing changes there.
get_property(nsb_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(target IN LISTS nsb_imported)
  get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT dirs)
    continue()
  endif()
  set(kept "")
  set(dropped FALSE)
  foreach(dir IN LISTS dirs)
    if(dir MATCHES "^\\$<" OR EXISTS "${dir}")
      list(APPEND kept "${dir}")
    else()
      set(dropped TRUE)
    endif()
  endforeach()
  if(dropped)
    list(APPEND kept ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
    set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
  endif()
endforeach()
