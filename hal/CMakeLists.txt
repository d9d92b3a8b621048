# hal/: hardware abstraction, in three targets so that the build itself keeps host/ off the backends:
#   avaloha::hal_api  the host loop's interfaces (api/include/hal/robot.hpp: Arm, Camera, Clock) and
#                     the monotonic clock; nothing else, and its own include folder;
#   avaloha::hal_dxl  the Dynamixel backend: termios serial port, bus driver, DxlArm, calibration
#                     files (protocol/ below it);
#   avaloha::servo_maintenance  scans, checked writes and moves on one bus (maintenance/);
#   avaloha::hal_uvc  the UVC camera backend (RealSense D405, ZED Mini) over OpenCV's V4L2 capture.
# Only the app layer, firmware-sim, tools and tests link the backends.
add_library(avaloha_hal_api STATIC api/src/robot.cpp)
add_library(avaloha::hal_api ALIAS avaloha_hal_api)
target_include_directories(avaloha_hal_api PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/api/include)
target_link_libraries(avaloha_hal_api PRIVATE avaloha_warnings)

# JSON files read with errors that name the file and key (calibrations, checkpoints, indexes).
find_package(nlohmann_json REQUIRED)
add_library(avaloha_json_file STATIC json/src/json_file.cpp)
add_library(avaloha::json_file ALIAS avaloha_json_file)
target_include_directories(avaloha_json_file PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/json/include)
target_link_libraries(avaloha_json_file PUBLIC nlohmann_json::nlohmann_json PRIVATE avaloha_warnings)
set_target_properties(avaloha_json_file PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_library(avaloha_hal_dxl STATIC
  src/serial_port.cpp
  src/serial_baud_termios2.cpp
  src/dxl_bus.cpp
  src/dxl_arm.cpp)
add_library(avaloha::hal_dxl ALIAS avaloha_hal_dxl)
target_include_directories(avaloha_hal_dxl PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(avaloha_hal_dxl PUBLIC avaloha::hal_api avaloha::protocol
                      PRIVATE avaloha::json_file avaloha_warnings)

# Servo maintenance (scans, checked register writes, ID / baud moves, reboot-and-wait): the one
# library bring-up, `avaloha dxl` and the bus demo call; results and typed errors, no front end.
add_library(avaloha_servo_maintenance STATIC maintenance/src/servo_maintenance.cpp)
add_library(avaloha::servo_maintenance ALIAS avaloha_servo_maintenance)
target_include_directories(avaloha_servo_maintenance PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/maintenance/include)
target_link_libraries(avaloha_servo_maintenance PUBLIC avaloha::hal_dxl PRIVATE avaloha_warnings)

# UVC cameras over OpenCV's V4L2 capture; its own target so the bus stack does not pull OpenCV in.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc videoio)
add_library(avaloha_hal_uvc STATIC src/uvc_camera.cpp)
add_library(avaloha::hal_uvc ALIAS avaloha_hal_uvc)
target_link_libraries(avaloha_hal_uvc PUBLIC avaloha::hal_api Threads::Threads
                      PRIVATE opencv_core opencv_imgproc opencv_videoio avaloha_warnings)
target_include_directories(avaloha_hal_uvc PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_include_directories(avaloha_hal_uvc SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
