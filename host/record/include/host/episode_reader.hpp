// Reads an episode the recorder wrote (or any file in the ALOHA layout): joint datasets, camera
// frames one at a time, root attributes. Every problem is a std::runtime_error naming the file
// and the dataset.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace avaloha::host {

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
  const std::vector<std::string>& cameras() const noexcept { return cameras_; }
  // One frame (RGB, rows top-down) of a camera; throws for an unknown camera or tick.
  void frame(const std::string& camera, std::int64_t tick, std::vector<std::uint8_t>& rgb,
             int& width, int& height) const;
  std::string text_attribute(const std::string& name) const;  // "" when absent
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
