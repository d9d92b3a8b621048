// Reads an episode the recorder wrote (or any file in the ALOHA layout): joint datasets, camera
// frames one at a time, root attributes. Every problem is a std::runtime_error naming the file
// and the dataset.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace avaloha::host {

// The episodes of a dataset folder in order: those index.json lists as kept (as avaloha collect
// writes it), or else every episode_N.hdf5 by N. Throws std::runtime_error for a torn index.
std::vector<std::filesystem::path> list_episode_files(const std::filesystem::path& dir);

class EpisodeReader {
 public:
  explicit EpisodeReader(const std::string& path);
  ~EpisodeReader();
  EpisodeReader(const EpisodeReader&) = delete;
  EpisodeReader& operator=(const EpisodeReader&) = delete;

  std::int64_t ticks() const noexcept { return ticks_; }
  int joints() const noexcept { return joints_; }
  // (ticks x joints), row-major, as double.
  const std::vector<double>& qpos() const noexcept { return qpos_; }
  const std::vector<double>& action() const noexcept { return action_; }
  // Any other 2-D dataset (e.g. "observations/qvel", "observations/all_qpos"), row-major;
  // throws naming it when it is missing or not 2-D.
  std::vector<double> matrix(const std::string& dataset, std::int64_t& rows, int& cols) const;
  bool has_dataset(const std::string& dataset) const noexcept;  // e.g. "policy_action"
  const std::vector<std::string>& cameras() const noexcept { return cameras_; }
  // One frame (RGB, rows top-down) of a camera; throws for an unknown camera or tick.
  void frame(const std::string& camera, std::int64_t tick, std::vector<std::uint8_t>& rgb,
             int& width, int& height) const;
  std::string text_attribute(const std::string& name) const;  // "" when absent
  // A 1-D array of strings (joint_names, camera_names); empty when absent or not one.
  std::vector<std::string> text_list_attribute(const std::string& name) const;
  // Reads every dataset whole and compares it with the SHA-256 the recorder stored in its
  // "sha256" attribute; throws naming the first dataset that differs (changed or damaged since
  // it was recorded). Returns the datasets checked and those that carry no checksum.
  struct Checksums {
    std::vector<std::string> checked, without;
  };
  Checksums verify_checksums() const;
  double number_attribute(const std::string& name, double fallback) const;

 private:
  struct File;
  std::string path_;
  std::unique_ptr<File> file_;
  std::int64_t ticks_ = 0;
  int joints_ = 0;
  std::vector<double> qpos_, action_;
  std::vector<std::string> cameras_;
};

}  // namespace avaloha::host
