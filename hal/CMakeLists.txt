# hal/: hardware abstraction. Depends on protocol/ only: the termios serial port, the Dynamixel bus
# driver, the Dynamixel arm (dxl_arm.hpp), and the host loop's interfaces (robot.hpp: Arm, Camera, Clock) with the monotonic clock.
add_library(avaloha_hal STATIC
  src/serial_port.cpp
  src/serial_baud_termios2.cpp
  src/dxl_bus.cpp
  src/robot.cpp
  src/dxl_arm.cpp)
add_library(avaloha::hal ALIAS avaloha_hal)
target_include_directories(avaloha_hal PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
find_package(nlohmann_json REQUIRED)  # calibration files
target_link_libraries(avaloha_hal PUBLIC avaloha::protocol PRIVATE nlohmann_json::nlohmann_json avaloha_warnings)

# UVC cameras (RealSense D405, ZED Mini side by side) over OpenCV's V4L2 capture; its own target so
# the bus stack does not pull OpenCV in.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc videoio)
add_library(avaloha_hal_uvc STATIC src/uvc_camera.cpp)
add_library(avaloha::hal_uvc ALIAS avaloha_hal_uvc)
target_link_libraries(avaloha_hal_uvc PUBLIC avaloha::hal Threads::Threads
                      PRIVATE ${OpenCV_LIBS} avaloha_warnings)
target_include_directories(avaloha_hal_uvc SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
