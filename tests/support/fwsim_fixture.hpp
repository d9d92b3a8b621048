// Test fixture: a firmware-sim process per test and a bus driver on one of its ptys.
#pragma once

#include <gtest/gtest.h>

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "app/fwsim_process.hpp"
#include "hal/dxl_bus.hpp"

namespace avaloha::testing {

inline std::unique_ptr<app::FirmwareSimProcess> start_fwsim(const std::vector<std::string>& args) {
  auto p = app::FirmwareSimProcess::start(AVALOHA_FWSIM_EXE, args);
  if (!p) {
    ADD_FAILURE() << p.error();
    return nullptr;
  }
  return std::make_unique<app::FirmwareSimProcess>(std::move(p.value()));
}

// Generous margins: CI runs sanitized builds on two busy cores, where firmware-sim can wait
// longer than 50 ms for a core (26 of 9000 replies late at 50 ms beside four CPU-bound
// processes); as run_avaloha's bus commands get. Only a reply that never comes pays it.
inline std::optional<hal::DxlBus> open_bus(const std::string& pty, double margin_ms = 200) {
  hal::BusConfig cfg;
  cfg.path = pty;
  cfg.timing.margin = std::chrono::microseconds(static_cast<long>(margin_ms * 1000));
  auto bus = hal::DxlBus::open(cfg);
  if (!bus) {
    ADD_FAILURE() << bus.error().message;
    return std::nullopt;
  }
  return std::move(bus.value());
}

inline std::vector<std::uint8_t> id_range(std::uint8_t first, std::uint8_t last) {
  std::vector<std::uint8_t> ids;
  for (unsigned i = first; i <= last; ++i)
    ids.push_back(static_cast<std::uint8_t>(i));
  return ids;
}

}  // namespace avaloha::testing
