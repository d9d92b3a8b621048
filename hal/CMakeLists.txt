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
