# hal/: hardware abstraction. Depends on protocol/ only. This stage holds the termios serial
# port and the Dynamixel bus driver; the arm/camera/clock interfaces come with the host loop.
add_library(avaloha_hal STATIC
  src/serial_port.cpp
  src/serial_baud_termios2.cpp
  src/dxl_bus.cpp)
add_library(avaloha::hal ALIAS avaloha_hal)
target_include_directories(avaloha_hal PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(avaloha_hal PUBLIC avaloha::protocol PRIVATE avaloha_warnings)
