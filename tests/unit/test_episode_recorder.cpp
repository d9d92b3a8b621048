// The episode recorder on its own (no loop, no backend): what a full ring does, the .partial that
// becomes the episode only when finished, numbered names, and the checksums a reader verifies.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "host/episode_reader.hpp"
#include "host/episode_recorder.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;

host::EpisodeInfo info_at(const fs::path& path, int cameras = 0) {
  host::EpisodeInfo info;
  info.path = path.string();
  info.task = "peg_insertion";
  info.seed = 7;
  info.joint_names = {"left_waist", "left_gripper"};
  for (int c = 0; c < cameras; ++c)
    info.cameras.push_back({"cam" + std::to_string(c), 8, 6});
  return info;
}

// Tick k: positions k and -k, velocity 0.5 k, command k + 0.25; a frame of value k.
host::TickRecord tick(std::int64_t k, std::vector<hal::FrameView>& frames,
                      std::vector<std::uint8_t>& pixels) {
  host::TickRecord r;
  r.tick = k;
  r.now_ns = k * 40'000'000;
  r.joints = 2;
  r.arms = 1;
  r.position[0] = static_cast<double>(k);
  r.position[1] = -static_cast<double>(k);
  r.velocity[0] = r.velocity[1] = 0.5 * static_cast<double>(k);
  r.command[0] = r.command[1] = static_cast<double>(k) + 0.25;
  std::fill(pixels.begin(), pixels.end(), static_cast<std::uint8_t>(k));
  for (auto& f : frames) {
    f.rgb = pixels.data();
    f.width = 8;
    f.height = 6;
  }
  r.frames = frames;
  return r;
}

TEST(EpisodeRecorder, TheEpisodeIsAPartialFileUntilFinishedThenHasItsNameAndEveryTick) {
  const auto dir = scratch("recorder_rename");
  const auto path = dir / "episode.hdf5";
  std::vector<hal::FrameView> frames(2);
  std::vector<std::uint8_t> pixels(8 * 6 * 3);
  host::EpisodeRecorder rec(info_at(path, 2));
  EXPECT_EQ(rec.partial_path(), path.string() + ".partial");
  for (std::int64_t k = 0; k < 30; ++k)
    rec.on_tick(tick(k, frames, pixels));
  // Before finish: only the .partial, never a file under the episode's name.
  EXPECT_TRUE(fs::exists(rec.partial_path()));
  EXPECT_FALSE(fs::exists(path));
  rec.set_attribute("stop", std::string("ticks done"));
  ASSERT_TRUE(rec.finish()) << rec.error();
  EXPECT_TRUE(fs::exists(path));
  EXPECT_FALSE(fs::exists(rec.partial_path()));
  EXPECT_EQ(rec.recorded(), 30);

  const host::EpisodeReader ep(path.string());
  ASSERT_EQ(ep.ticks(), 30);
  for (std::int64_t k = 0; k < 30; ++k) {
    EXPECT_EQ(ep.qpos()[static_cast<std::size_t>(2 * k)], static_cast<double>(k));
    EXPECT_EQ(ep.qpos()[static_cast<std::size_t>(2 * k + 1)], -static_cast<double>(k));
    EXPECT_EQ(ep.action()[static_cast<std::size_t>(2 * k)], static_cast<double>(k) + 0.25);
  }
  EXPECT_EQ(ep.text_attribute("stop"), "ticks done");
  EXPECT_EQ(ep.text_attribute("task"), "peg_insertion");
  std::vector<std::uint8_t> rgb;
  int w = 0, h = 0;
  ep.frame("cam1", 17, rgb, w, h);
  ASSERT_EQ(rgb.size(), pixels.size());
  EXPECT_EQ(rgb[5], 17);
}

TEST(EpisodeRecorder, AnUnfinishedEpisodeStaysPartialAndADiscardedOneLeavesNothing) {
  const auto dir = scratch("recorder_unfinished");
  std::vector<hal::FrameView> frames;
  std::vector<std::uint8_t> pixels(3);
  {
    host::EpisodeRecorder rec(info_at(dir / "kept.hdf5"));
    for (std::int64_t k = 0; k < 5; ++k)
      rec.on_tick(tick(k, frames, pixels));
  }  // destroyed without finish: a crash's state, for `avaloha recover`
  EXPECT_TRUE(fs::exists(dir / "kept.hdf5.partial"));
  EXPECT_FALSE(fs::exists(dir / "kept.hdf5"));
  {
    host::EpisodeRecorder rec(info_at(dir / "gone.hdf5"));
    rec.on_tick(tick(0, frames, pixels));
    rec.discard();
  }
  EXPECT_FALSE(fs::exists(dir / "gone.hdf5.partial"));
  EXPECT_FALSE(fs::exists(dir / "gone.hdf5"));
  // An episode's name is never taken twice.
  std::ofstream(dir / "taken.hdf5") << "x";
  EXPECT_THROW(host::EpisodeRecorder(info_at(dir / "taken.hdf5")), std::runtime_error);
}

TEST(EpisodeRecorder, ARingOfOneSlotLosesNoTickWhenTheLoopMayWaitAndCountsEveryDropWhenNot) {
  const auto dir = scratch("recorder_ring");
  std::vector<hal::FrameView> frames(1);
  std::vector<std::uint8_t> pixels(8 * 6 * 3);
  for (const bool wait : {true, false}) {
    auto info = info_at(dir / (wait ? "wait.hdf5" : "drop.hdf5"), 1);
    info.queue_ticks = 1;
    info.wait_when_full = wait;
    host::EpisodeRecorder rec(info);
    constexpr std::int64_t kTicks = 200;
    for (std::int64_t k = 0; k < kTicks; ++k)
      rec.on_tick(tick(k, frames, pixels));
    ASSERT_TRUE(rec.finish()) << rec.error();
    // Every offered tick is either in the file or counted as dropped, and the file keeps the
    // order it was given.
    EXPECT_EQ(rec.recorded() + rec.dropped(), kTicks);
    if (wait) {
      EXPECT_EQ(rec.dropped(), 0);
    }
    const host::EpisodeReader ep(info.path);
    ASSERT_EQ(ep.ticks(), rec.recorded());
    for (std::int64_t t = 1; t < ep.ticks(); ++t)
      EXPECT_LT(ep.qpos()[static_cast<std::size_t>(2 * (t - 1))],
                ep.qpos()[static_cast<std::size_t>(2 * t)]);
    EXPECT_EQ(ep.number_attribute("dropped_ticks", -1), static_cast<double>(rec.dropped()));
  }
}

TEST(EpisodeRecorder, NumberedNamesTakeTheFirstIndexWithNeitherAnEpisodeNorItsPartial) {
  const auto dir = scratch("recorder_numbered");
  const std::string pattern = (dir / "episode_{n}.hdf5").string();
  EXPECT_EQ(host::next_numbered_path(pattern), (dir / "episode_0.hdf5").string());
  std::ofstream(dir / "episode_0.hdf5") << "x";
  std::ofstream(dir / "episode_1.hdf5.partial") << "x";  // a crashed recording keeps its index
  EXPECT_EQ(host::next_numbered_path(pattern), (dir / "episode_2.hdf5").string());
  EXPECT_EQ(host::next_numbered_path((dir / "fixed.hdf5").string()), (dir / "fixed.hdf5").string());
}

TEST(EpisodeRecorder, EveryDatasetCarriesAChecksumThatAChangedByteBreaks) {
  const auto dir = scratch("recorder_checksums");
  const auto path = dir / "episode.hdf5";
  std::vector<hal::FrameView> frames(1);
  std::vector<std::uint8_t> pixels(8 * 6 * 3);
  auto info = info_at(path, 1);
  info.compression = 0;  // the frames' bytes lie in the file as they are
  {
    host::EpisodeRecorder rec(info);
    for (std::int64_t k = 0; k < 12; ++k)
      rec.on_tick(tick(k, frames, pixels));
    rec.add_table("teleop/messages", {"a", "b"}, {1, 2, 3, 4});
    ASSERT_TRUE(rec.finish()) << rec.error();
  }
  const auto sums = host::EpisodeReader(path.string()).verify_checksums();
  EXPECT_GE(sums.checked.size(), 5u);  // qpos, qvel, action, the camera, the table
  EXPECT_TRUE(sums.without.empty());
  // Tick 9's frame is 144 bytes of 9 (and no other tick's is): change one of them.
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::string run(144, '\x09');
  const auto at = bytes.find(run);
  ASSERT_NE(at, std::string::npos);
  ASSERT_EQ(bytes.find(run, at + 1), std::string::npos);
  bytes[at + 10] = '\x0a';
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
  try {
    host::EpisodeReader(path.string()).verify_checksums();
    FAIL() << "a changed frame passed its checksum";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cam0"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace avaloha::testing
