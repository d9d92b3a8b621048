# hal/: hardware abstraction. Depends on protocol/ only: the termios serial port, the Dynamixel bus
# driver, and the host loop's interfaces (robot.hpp: Arm, Camera, Clock) with the monotonic clock.
add_library(avaloha_hal STATIC
  src/serial_port.cpp
  src/serial_baud_termios2.cpp
  src/dxl_bus.cpp
  src/robot.cpp)
add_library(avaloha::hal ALIAS avaloha_hal)
target_include_directories(avaloha_hal PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(avaloha_hal PUBLIC avaloha::protocol PRIVATE avaloha_warnings)
