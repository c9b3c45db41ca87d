cmake_minimum_required(VERSION 3.8)
project(cage_planner_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(shape_msgs REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(unique_identifier_msgs REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ObjectMesh.msg"
  "msg/FingerPair.msg"
  "msg/CagingSet.msg"
  "msg/Tunnel.msg"
  "msg/CagingResult.msg"
  "srv/ComputeCagingSets.srv"
  "srv/FindImmobilizingGrasps.srv"
  "action/PlanCage.action"
  DEPENDENCIES std_msgs geometry_msgs shape_msgs action_msgs builtin_interfaces
    unique_identifier_msgs
)

# Pitfall 1 of shared/ROS_WHEELS.md: the PyPI wheels export
# <pkg>::<pkg>__rosidl_generator_py targets whose include directories point
# at the wheel build machine (/opt/python/cp311-cp311/...), which makes the
# generate step fail with "includes non-existent path".  Point them at this
# machine's Python and NumPy headers instead.  This must come after
# rosidl_generate_interfaces(): some targets (service_msgs') only exist from
# then on.
set(_cage_planner_py_includes "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
set(_cage_planner_py_targets "")
foreach(_dep
    std_msgs geometry_msgs shape_msgs builtin_interfaces service_msgs
    type_description_interfaces action_msgs unique_identifier_msgs)
  list(APPEND _cage_planner_py_targets "${_dep}::${_dep}__rosidl_generator_py")
endforeach()
# Also sweep every other imported generator_py target that the dependencies
# pulled in transitively (CMake >= 3.21 lists imported targets).
if(NOT CMAKE_VERSION VERSION_LESS 3.21)
  get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(_target IN LISTS _imported)
    if(_target MATCHES "__rosidl_generator_py$")
      list(APPEND _cage_planner_py_targets "${_target}")
    endif()
  endforeach()
endif()
list(REMOVE_DUPLICATES _cage_planner_py_targets)
foreach(_target IN LISTS _cage_planner_py_targets)
  if(TARGET ${_target})
    set_target_properties(${_target} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${_cage_planner_py_includes}")
    message(STATUS "Include directories of ${_target} set to this machine's Python/NumPy")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
