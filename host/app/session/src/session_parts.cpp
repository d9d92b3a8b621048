// What a run leaves behind: numbered names, the trajectory, the black box.
#include "session_parts.hpp"

#include <fstream>
#include <sstream>

#include "protocol/robot_description.hpp"

namespace avaloha::app::detail {

namespace fs = std::filesystem;
using json = nlohmann::json;

bool write_file(const fs::path& path, const std::string& text, std::vector<std::string>& errors) {
  std::ofstream f(path, std::ios::binary);
  f << text;
  f.close();
  if (f) return true;
  errors.push_back("could not write " + path.string() + " (disk full?)");
  return false;
}

std::string black_box_text(const host::Loop& loop, const Backend& b) {
  json rows = json::array();
  for (const auto& e : loop.black_box()) {
    json st = json::array();
    for (std::size_t a = 0; a < b.arms.size(); ++a)
      st.push_back(hal::io_status_name(e.read_status[a]));
    rows.push_back(
        {{"tick", e.tick},
         {"t", e.now_ns / 1e9},
         {"work_us", e.work_ns / 1e3},
         {"read", st},
         {"position", std::vector<double>(e.position.begin(), e.position.begin() + e.joints)},
         {"command", std::vector<double>(e.command.begin(), e.command.begin() + e.joints)}});
  }
  json arms = json::array();
  for (hal::Arm* a : b.arms)
    arms.push_back(
        {{"name", a->name()}, {"state", hal::arm_state_name(a->state())}, {"why", a->why()}});
  return json({{"why", loop.why()}, {"joints", b.joint_names()}, {"arms", arms}, {"ticks", rows}})
             .dump(1) +
         "\n";
}

std::string trajectory_text(const std::vector<std::string>& names,
                            const std::vector<host::TickRecord>& rows) {
  std::ostringstream csv;
  csv.precision(17);
  csv << "tick,t";
  for (const auto& nm : names)
    csv << ",q_" << nm;
  for (const auto& nm : names)
    csv << ",cmd_" << nm;
  csv << "\n";
  for (const auto& r : rows) {
    csv << r.tick << "," << r.now_ns / 1e9;
    for (int k = 0; k < r.joints; ++k)
      csv << "," << r.position[k];
    for (int k = 0; k < r.joints; ++k)
      csv << "," << r.command[k];
    csv << "\n";
  }
  return csv.str();
}

}  // namespace avaloha::app::detail
