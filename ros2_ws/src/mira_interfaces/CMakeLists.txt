cmake_minimum_required(VERSION 3.16)
project(mira_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CaptureSet.msg"
  "msg/CapturedView.msg"
  "srv/ResetTask.srv"
  "srv/EvaluateTask.srv"
  "srv/GetOraclePoses.srv"
  "srv/GetCameraPose.srv"
  "srv/RenderViews.srv"
  "srv/SaveScene.srv"
  "srv/LoadScene.srv"
  "srv/QueryPick.srv"
  "srv/QueryPlace.srv"
  "srv/InjectFault.srv"
  "srv/SetTaskModel.srv"
  "srv/PinScene.srv"
  "srv/PixelToPose.srv"
  "srv/RecordDemonstration.srv"
  "srv/DeleteDemonstration.srv"
  "srv/AbandonScene.srv"
  "srv/GetToolPose.srv"
  "srv/MoveTool.srv"
  "srv/GetSceneInfo.srv"
  "action/Capture.action"
  "action/CalibrateCamera.action"
  "action/FitScene.action"
  "action/Kit.action"
  "action/ExecutePickPlace.action"
  "action/TeachScene.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs sensor_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
