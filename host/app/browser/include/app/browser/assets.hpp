// The headset page's files (host/app/web), built into the binary: nothing is fetched at run time.
#pragma once

#include <span>
#include <string_view>

namespace avaloha::app::browser {

struct Asset {
  std::string_view path;  // "/index.html"
  std::string_view type;  // its Content-Type
  std::string_view body;
};
std::span<const Asset> page_assets() noexcept;
const Asset* find_asset(std::string_view path) noexcept;

}  // namespace avaloha::app::browser
