// `avaloha dataset export --format lerobot` from the outside: two scripted episodes with six
// cameras exported, then every rule of the facts sheet (shared/docs/lerobot_dataset_facts.md,
// section 0) checked on the files, the data read by an independent reader (hyparquet) value for
// value against the HDF5, the videos decoded at their timestamps (our decoder, and ffprobe where
// it is installed), and the export's failure modes: an interruption leaves nothing that looks
// whole, a killed one is started clean, bad input is one line.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "app/lerobot_dataset.hpp"
#include "app/lerobot_export.hpp"
#include "app/lerobot_recorder.hpp"
#include "app/mp4_video.hpp"
#include "host/episode_reader.hpp"
#include "parquet/parquet.hpp"
#include "support/run_cli.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace fs = std::filesystem;
namespace pq = avaloha::parquet;
using json = nlohmann::json;

// stdout and stderr of a command line (run_cli.hpp).
std::string run(const std::string& cmd) {
  return run_command(cmd).out;
}

json read_json(const fs::path& p) {
  std::ifstream f(p);
  return json::parse(f);
}

std::vector<fs::path> sorted_files(const fs::path& dir, const std::string& ext) {
  std::vector<fs::path> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().extension() == ext) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

// Two scripted peg-insertion episodes with six 96x128 cameras, collected once for the suite,
// and their export (H.264, so the test does not wait on AV1 encoding).
class LeRobotExport : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
#ifdef AVALOHA_LEROBOT_FIXTURE
    // Made once by ctest's fixture (tests/integration/lerobot_fixture.cmake).
    if (fs::exists(fs::path(AVALOHA_LEROBOT_FIXTURE) / "ready")) {
      fixture_ = new fs::path(AVALOHA_LEROBOT_FIXTURE);
      root_ = new fs::path(scratch("lerobot_export"));
      std::ifstream log(*fixture_ / "export.log");
      export_out_ = new std::string((std::istreambuf_iterator<char>(log)), {});
      return;
    }
#endif
    root_ = new fs::path(scratch("lerobot_export"));
    fixture_ = new fs::path(*root_);
    const auto r = run_avaloha("collect --task peg_insertion --episodes 2 --cameras 96x128 --out " +
                               (*root_ / "hdf5").string());
    ASSERT_EQ(r.code, 0) << r.out;
    const auto e = run_avaloha("dataset export --format lerobot --codec h264 --from " +
                               (*root_ / "hdf5").string() + " --out " +
                               (*root_ / "lerobot").string() + " --task \"insert the peg\"");
    export_out_ = new std::string(e.out);
    ASSERT_EQ(e.code, 0) << e.out;
    const auto l = run_avaloha(
        "collect --task peg_insertion --episodes 2 --cameras 96x128 --format lerobot "
        "--task-text \"insert the peg\" --out " +
        (*root_ / "live").string());
    ASSERT_EQ(l.code, 0) << l.out;
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(*root_, ec);
    delete root_;
    delete fixture_;
    delete export_out_;
  }
  // The episodes and their export (read only); root_: this process's own scratch.
  static fs::path hdf5() {
    return *fixture_ / "hdf5";
  }
  static fs::path ds() {
    return *fixture_ / "lerobot";
  }
  // The same two seeds recorded straight into a LeRobot dataset (collect --format lerobot).
  static fs::path live() {
    return *fixture_ / "live";
  }
  // Every rule holds for both: the export and the live recording.
  static std::vector<fs::path> datasets() {
    return {ds(), live()};
  }
  static inline fs::path* root_ = nullptr;
  static inline fs::path* fixture_ = nullptr;
  static inline std::string* export_out_ = nullptr;
};

TEST_F(LeRobotExport, SaysItsProgressAndWhereTheDatasetIs) {
  EXPECT_NE(export_out_->find("[1/2]"), std::string::npos) << *export_out_;
  EXPECT_NE(export_out_->find("left"), std::string::npos) << *export_out_;
  EXPECT_NE(export_out_->find("--dataset.root=" + ds().string()), std::string::npos)
      << *export_out_;
  EXPECT_FALSE(fs::exists(ds().string() + ".partial"));
}

// Rule 1: info.json's version, an integer fps, the five default features, exact totals.
TEST_F(LeRobotExport, Rule1InfoHoldsTheVersionFpsDefaultFeaturesAndExactTotals) {
  for (const fs::path& dir : datasets()) {
    SCOPED_TRACE(dir.string());
    const json info = read_json(dir / "meta" / "info.json");
    EXPECT_EQ(info["codebase_version"], "v3.0");
    EXPECT_TRUE(info["fps"].is_number_integer());
    EXPECT_EQ(info["fps"], 25);
    for (const char* f : {"timestamp", "frame_index", "episode_index", "index", "task_index"})
      EXPECT_TRUE(info["features"].contains(f)) << f;
    std::int64_t frames = 0;
    for (const auto& f : sorted_files(hdf5(), ".hdf5"))
      frames += host::EpisodeReader(f.string()).ticks();
    EXPECT_EQ(info["total_episodes"], 2);
    EXPECT_EQ(info["total_frames"], frames);
    EXPECT_EQ(info["total_tasks"], 1);
    EXPECT_EQ(info["features"]["observation.state"]["shape"], json::array({21}));
    EXPECT_EQ(info["features"]["observation.images.zed_cam_left"]["shape"],
              json::array({96, 128, 3}));
    EXPECT_EQ(info["features"]["observation.images.zed_cam_left"]["names"][2], "channels");
  }
}

// Rule 2: one column per non-video feature and nothing else; [N] features lists of N, scalars
// plain columns. Read by hyparquet, an independent reader.
TEST_F(LeRobotExport, Rule2DataHoldsOneColumnPerNonVideoFeatureReadAlikeByHyparquet) {
  for (const fs::path& dir : datasets()) {
    SCOPED_TRACE(dir.string());
    const json info = read_json(dir / "meta" / "info.json");
    std::set<std::string> want;
    for (const auto& [k, f] : info["features"].items())
      if (f["dtype"] != "video") want.insert(k);
    const auto files = sorted_files(dir / "data", ".parquet");
    ASSERT_FALSE(files.empty());
    for (const auto& f : files) {
      const auto t = pq::read_file(f.string());
      std::set<std::string> have;
      for (const auto& c : t.columns) {
        have.insert(c.name);
        const auto shape = info["features"][c.name]["shape"];
        EXPECT_EQ(c.list, shape[0].get<int>() > 1 || shape.size() > 1) << c.name;
      }
      EXPECT_EQ(have, want) << f;
#ifdef AVALOHA_PARQUET_READER
      const json j = json::parse(run("node " AVALOHA_PARQUET_READER " " + f.string()));
      ASSERT_EQ(j["num_rows"].get<std::int64_t>(), t.rows);
      const auto& state = t.values[t.index("observation.state")];
      for (std::int64_t r = 0; r < t.rows; r += 37) {
        const auto& row = j["rows"][static_cast<std::size_t>(r)];
        ASSERT_EQ(row["observation.state"].size(), 21u);
        for (int k = 0; k < 21; ++k)
          EXPECT_EQ(row["observation.state"][k].get<double>(),
                    state.reals[static_cast<std::size_t>(r * 21 + k)]);
        EXPECT_EQ(std::stoll(row["index"].get<std::string>()),
                  t.values[t.index("index")].ints[static_cast<std::size_t>(r)]);
      }
#endif
    }
  }
}

#ifdef AVALOHA_PARQUET_DUCKDB
// Every Parquet file the export writes (data, meta/episodes, meta/tasks) read by DuckDB, a second
// independent reader: the same columns and types, and every value equal to what we wrote.
TEST_F(LeRobotExport, EveryParquetFileReadsAlikeInDuckDb) {
  for (const fs::path& dir : datasets()) {
    SCOPED_TRACE(dir.string());
    auto type_name = [](const pq::Column& c) {
      std::string t = c.type == pq::Physical::kFloat    ? "FLOAT"
                      : c.type == pq::Physical::kDouble ? "DOUBLE"
                      : c.type == pq::Physical::kInt64  ? "BIGINT"
                      : c.utf8                          ? "VARCHAR"
                                                        : "?";
      return c.list ? t + "[]" : t;
    };
    auto files = sorted_files(dir / "data", ".parquet");
    for (const auto& f : sorted_files(dir / "meta", ".parquet"))
      files.push_back(f);
    ASSERT_GE(files.size(), 3u);
    for (const auto& f : files) {
      const auto t = pq::read_file(f.string());
      const json j = json::parse(run("node " AVALOHA_PARQUET_DUCKDB " read " + f.string()));
      ASSERT_EQ(j["schema"].size(), t.columns.size()) << f;
      // An image's statistics are nested 3x1x1 (LeRobot's shape; we read them flattened).
      auto nested = [](const pq::Column& c) {
        return c.name.rfind("stats/observation.images.", 0) == 0 &&
               c.name.find("/count") == std::string::npos;
      };
      for (std::size_t c = 0; c < t.columns.size(); ++c) {
        EXPECT_EQ(j["schema"][c][0], t.columns[c].name) << f;
        EXPECT_EQ(j["schema"][c][1], type_name(t.columns[c]) + (nested(t.columns[c]) ? "[][]" : ""))
            << f << " " << t.columns[c].name;
      }
      ASSERT_EQ(j["rows"].size(), static_cast<std::size_t>(t.rows)) << f;
      for (std::size_t c = 0; c < t.columns.size(); ++c) {
        const auto& col = t.columns[c];
        const auto& v = t.values[c];
        for (std::size_t r = 0; r < static_cast<std::size_t>(t.rows); ++r) {
          json cell = j["rows"][r][col.name];
          if (nested(col)) {  // [[[a]], [[b]], [[c]]] -> [a, b, c]
            json flat = json::array();
            for (const auto& x : cell) {
              EXPECT_EQ(x.size(), 1u);
              EXPECT_EQ(x[0].size(), 1u);
              flat.push_back(x[0][0]);
            }
            cell = flat;
          }
          const std::string what = f.string() + " " + col.name + " row " + std::to_string(r);
          auto same = [&](const json& x, std::size_t i) {
            if (col.type == pq::Physical::kInt64)
              return x.get<std::string>() == std::to_string(v.ints[i]);
            if (col.type == pq::Physical::kFloat)
              return static_cast<float>(x.get<double>()) == static_cast<float>(v.reals[i]);
            if (col.type == pq::Physical::kDouble) return x.get<double>() == v.reals[i];
            return x.get<std::string>() == v.texts[i];
          };
          if (!col.list) {
            ASSERT_TRUE(same(cell, r)) << what << ": " << cell;
            continue;
          }
          ASSERT_EQ(cell.size(), static_cast<std::size_t>(v.offsets[r + 1] - v.offsets[r])) << what;
          for (std::size_t k = 0; k < cell.size(); ++k)
            ASSERT_TRUE(same(cell[k], static_cast<std::size_t>(v.offsets[r]) + k)) << what;
        }
      }
    }
  }
}
#endif

// Rule 3 and the round trip: index is the global row, frame_index restarts per episode,
// timestamp is float32(frame_index / fps); state and action are the HDF5's, bit for bit.
TEST_F(LeRobotExport, Rule3IndicesAndTimestampsAndTheHdf5ValuesBitForBit) {
  for (const fs::path& dir : datasets()) {
    SCOPED_TRACE(dir.string());
    std::int64_t row = 0;
    std::vector<double> state, action;
    std::vector<std::int64_t> index, frame, episode;
    std::vector<double> stamp;
    for (const auto& f : sorted_files(dir / "data", ".parquet")) {
      const auto t = pq::read_file(f.string());
      const auto& s = t.values[t.index("observation.state")].reals;
      const auto& a = t.values[t.index("action")].reals;
      state.insert(state.end(), s.begin(), s.end());
      action.insert(action.end(), a.begin(), a.end());
      for (const char* c : {"index", "frame_index", "episode_index"}) {
        const auto& v = t.values[t.index(c)].ints;
        auto& into = std::string(c) == "index"         ? index
                     : std::string(c) == "frame_index" ? frame
                                                       : episode;
        into.insert(into.end(), v.begin(), v.end());
      }
      const auto& ts = t.values[t.index("timestamp")].reals;
      stamp.insert(stamp.end(), ts.begin(), ts.end());
    }
    std::int64_t e = 0;
    for (const auto& f : sorted_files(hdf5(), ".hdf5")) {
      host::EpisodeReader r(f.string());
      for (std::int64_t t = 0; t < r.ticks(); ++t, ++row) {
        const auto i = static_cast<std::size_t>(row);
        ASSERT_EQ(index[i], row);
        ASSERT_EQ(frame[i], t);
        ASSERT_EQ(episode[i], e);
        ASSERT_EQ(stamp[i], static_cast<double>(static_cast<float>(static_cast<double>(t) / 25)));
        for (int k = 0; k < 21; ++k) {
          const auto at = static_cast<std::size_t>(t * 21 + k);
          ASSERT_EQ(static_cast<float>(state[i * 21 + static_cast<std::size_t>(k)]),
                    static_cast<float>(r.qpos()[at]));
          ASSERT_EQ(static_cast<float>(action[i * 21 + static_cast<std::size_t>(k)]),
                    static_cast<float>(r.action()[at]));
        }
      }
      ++e;
    }
    EXPECT_EQ(static_cast<std::size_t>(row), index.size());
  }
}

// Rules 4 and 5: row i of meta/episodes is episode i, its rows contiguous, in one data file, a
// row group each.
TEST_F(LeRobotExport, Rules4And5EpisodesAreContiguousOnePerRowAndOneRowGroupEach) {
  for (const fs::path& dir : datasets()) {
    SCOPED_TRACE(dir.string());
    const auto d = app::read_lerobot_dataset(dir.string());
    ASSERT_EQ(d.episode_rows.size(), 2u);
    std::int64_t next = 0;
    for (std::size_t i = 0; i < d.episode_rows.size(); ++i) {
      const auto& e = d.episode_rows[i];
      EXPECT_EQ(e.index, static_cast<std::int64_t>(i));
      EXPECT_EQ(e.from, next);
      next = e.to;
      const auto t = pq::read_file(d.data_file(e));
      const auto& ep = t.values[t.index("episode_index")].ints;
      EXPECT_EQ(std::count(ep.begin(), ep.end(), e.index), e.length);
      EXPECT_EQ(e.tasks, std::vector<std::string>{"insert the peg"});
    }
    EXPECT_EQ(next, d.frames);
  }
}

// Rule 6: tasks.parquet carries the pandas metadata that makes `task` its index.
TEST_F(LeRobotExport, Rule6TasksCarryThePandasIndex) {
  for (const fs::path& dir : datasets()) {
    SCOPED_TRACE(dir.string());
    const auto t = pq::read_file((dir / "meta" / "tasks.parquet").string());
    bool found = false;
    for (const auto& [k, v] : t.metadata)
      if (k == "pandas") {
        const auto m = json::parse(v);
        EXPECT_EQ(m["index_columns"], json::array({"task"}));
        EXPECT_EQ(m["columns"][1]["name"], "task");
        found = true;
      }
    EXPECT_TRUE(found);
    EXPECT_EQ(t.values[t.index("task")].texts, std::vector<std::string>{"insert the peg"});
    EXPECT_EQ(t.values[t.index("task_index")].ints, std::vector<std::int64_t>{0});
  }
}

// Rule 7: in every mp4, frame k of an episode is presented at from_timestamp + k / fps within
// 1e-4 s, and the frames are the recorded ones within the codec's loss.
TEST_F(LeRobotExport, Rule7EveryFrameIsPresentedAtItsTimestampAndLooksLikeTheRecording) {
  // The export puts every episode of a camera in one stream; the live recording one an episode.
  for (const fs::path& dir : datasets()) {
    SCOPED_TRACE(dir.string());
    const auto d = app::read_lerobot_dataset(dir.string());
    const auto files = sorted_files(hdf5(), ".hdf5");
    ASSERT_EQ(d.episode_rows.size(), files.size());
    for (const auto& cam : d.cameras) {
      std::unique_ptr<app::Mp4Reader> r;
      std::string open;
      double worst_mae = 0;
      std::int64_t k = 0;
      for (std::size_t e = 0; e < d.episode_rows.size(); ++e) {
        const auto& row = d.episode_rows[e];
        const std::string file = d.video_file(row, cam);
        if (file != open) {
          if (r) {
            app::DecodedFrame extra;
            EXPECT_FALSE(r->next(extra)) << open << " holds more frames than its episodes";
          }
          r = std::make_unique<app::Mp4Reader>(file);
          open = file;
          EXPECT_EQ(r->codec(), "h264");
          EXPECT_EQ(r->timescale() % 25, 0);
        }
        double from = -1;
        for (const auto& v : row.videos)
          if (v.key == cam) from = v.from_timestamp;
        host::EpisodeReader reader(files[e].string());
        app::DecodedFrame f;
        for (std::int64_t t = 0; t < row.length; ++t, ++k) {
          ASSERT_TRUE(r->next(f)) << cam << " episode " << e << " frame " << t;
          ASSERT_NEAR(f.pts_s, from + static_cast<double>(t) / 25, 1e-4)
              << cam << " episode " << e << " frame " << t;
          if (t % 50 != 0) continue;
          std::vector<std::uint8_t> rgb;
          int w = 0, h = 0;
          reader.frame(cam.substr(std::string("observation.images.").size()), t, rgb, w, h);
          double sum = 0;
          for (std::size_t i = 0; i < rgb.size(); ++i)
            sum += std::abs(static_cast<int>(rgb[i]) - static_cast<int>(f.rgb[i]));
          worst_mae = std::max(worst_mae, sum / static_cast<double>(rgb.size()));
        }
      }
      EXPECT_EQ(k, d.frames) << cam;
      // H.264 at crf 30 on 96x128 renders: a mean absolute error of a few levels of 255.
      EXPECT_LT(worst_mae, 12.0) << cam;
    }
  }
}

TEST_F(LeRobotExport, Rule7FfprobeSeesAConstantRateFromZero) {
  if (std::system("command -v ffprobe >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "ffprobe is not installed (apt install ffmpeg)";
  for (const fs::path& dir : datasets()) {
    SCOPED_TRACE(dir.string());
    const auto d = app::read_lerobot_dataset(dir.string());
    // Each file of the first camera from its first frame (one file in the export, one an episode
    // in the live recording): every frame at k / fps from 0, all the dataset's frames in all.
    std::set<std::string> files;
    for (const auto& e : d.episode_rows)
      files.insert(d.video_file(e, d.cameras[0]));
    std::int64_t total = 0;
    for (const auto& file : files) {
      const std::string out =
          run("ffprobe -v error -select_streams v:0 -show_entries frame=pts_time "
              "-of csv=p=0 " +
              file);
      std::istringstream lines(out);
      std::string line;
      std::int64_t k = 0;
      while (std::getline(lines, line)) {
        if (line.empty()) continue;
        ASSERT_NEAR(std::stod(line), static_cast<double>(k) / 25, 1e-4) << file << " frame " << k;
        ++k;
      }
      total += k;
    }
    EXPECT_EQ(total, d.frames);
  }
}

// Rule 8: stats.json for every feature, mean and std for state and action, images per channel.
TEST_F(LeRobotExport, Rule8StatsCoverEveryFeatureWithImagesPerChannel) {
  for (const fs::path& dir : datasets()) {
    SCOPED_TRACE(dir.string());
    const json stats = read_json(dir / "meta" / "stats.json");
    const json info = read_json(dir / "meta" / "info.json");
    for (const auto& [k, f] : info["features"].items())
      EXPECT_TRUE(stats.contains(k)) << k;
    for (const char* k : {"observation.state", "action"}) {
      EXPECT_EQ(stats[k]["mean"].size(), 21u);
      EXPECT_EQ(stats[k]["std"].size(), 21u);
    }
    const auto& img = stats["observation.images.overhead_cam"];
    ASSERT_EQ(img["mean"].size(), 3u);
    EXPECT_TRUE(img["mean"][0].is_array() && img["mean"][0][0].is_array());
    EXPECT_GE(img["min"][0][0][0].get<double>(), 0.0);
    EXPECT_LE(img["max"][0][0][0].get<double>(), 1.0);
    // The state's mean is the frames' mean: recompute it from the HDF5.
    double sum = 0;
    std::int64_t n = 0;
    for (const auto& f : sorted_files(hdf5(), ".hdf5")) {
      host::EpisodeReader r(f.string());
      for (std::int64_t t = 0; t < r.ticks(); ++t, ++n)
        sum += static_cast<float>(r.qpos()[static_cast<std::size_t>(t * 21)]);
    }
    EXPECT_NEAR(stats["observation.state"]["mean"][0].get<double>(), sum / static_cast<double>(n),
                1e-9);
    EXPECT_EQ(stats["observation.state"]["count"][0], n);
  }
}

TEST_F(LeRobotExport, InfoSaysWhatTheDatasetHolds) {
  const auto r = run_avaloha("dataset info --json " + ds().string());
  ASSERT_EQ(r.code, 0) << r.out;
  const json j = json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(j["episodes"], 2);
  EXPECT_EQ(j["fps"], 25);
  EXPECT_EQ(j["cameras"].size(), 6u);
  EXPECT_EQ(j["tasks"], json::array({"insert the peg"}));
  const auto text = run_avaloha("dataset info " + ds().string());
  ASSERT_EQ(text.code, 0) << text.out;
  EXPECT_NE(text.out.find("observation.state: float32 [21]"), std::string::npos) << text.out;
  // Each episode with what the recording says of itself: the live one's seeds are collect's.
  const auto live_info = run_avaloha("dataset info --json " + live().string());
  ASSERT_EQ(live_info.code, 0) << live_info.out;
  const json l = json::parse(live_info.out.substr(live_info.out.find('{')));
  ASSERT_EQ(l["episode_rows"].size(), 2u);
  for (int e = 0; e < 2; ++e) {
    EXPECT_EQ(l["episode_rows"][e]["seed"], e);
    EXPECT_EQ(l["episode_rows"][e]["sim_task"], "peg_insertion");
    EXPECT_EQ(l["episode_rows"][e]["stage"], 4);
    EXPECT_EQ(l["episode_rows"][e]["to"].get<std::int64_t>() -
                  l["episode_rows"][e]["from"].get<std::int64_t>(),
              l["episode_rows"][e]["length"].get<std::int64_t>());
  }
  const auto live_text = run_avaloha("dataset info " + live().string());
  const auto& e1 = l["episode_rows"][1];
  const std::string line = "episode 1: " + std::to_string(e1["length"].get<std::int64_t>()) +
                           " frames [" + std::to_string(e1["from"].get<std::int64_t>()) + ", " +
                           std::to_string(e1["to"].get<std::int64_t>()) +
                           "), peg_insertion seed 1, stage 4";
  EXPECT_NE(live_text.out.find(line), std::string::npos) << live_text.out;
}

// The round trip's other half: an exported episode's actions, replayed on the simulation from
// the task and seed the export kept, reach the stage the HDF5 episode reaches.
TEST_F(LeRobotExport, AReplayOfAnExportedEpisodeReachesTheSameStageAsTheOriginal) {
  for (int e = 0; e < 4; ++e) {  // the export's two episodes, then the live recording's
    const auto a =
        run_avaloha("replay --json --check --dataset " + (e < 2 ? ds() : live()).string() +
                    " --episode " + std::to_string(e % 2));
    ASSERT_EQ(a.code, 0) << a.out;
    const auto b = run_avaloha("replay --json --check --episode " +
                               (hdf5() / ("episode_" + std::to_string(e % 2) + ".hdf5")).string());
    ASSERT_EQ(b.code, 0) << b.out;
    const json ja = json::parse(a.out.substr(a.out.find('{')));
    const json jb = json::parse(b.out.substr(b.out.find('{')));
    EXPECT_EQ(ja["replay"]["final_stage"], jb["replay"]["final_stage"]) << e;
    EXPECT_EQ(ja["replay"]["best_stage"], jb["replay"]["best_stage"]) << e;
    EXPECT_EQ(ja["recorded_stage"], jb["recorded_stage"]) << e;
    EXPECT_EQ(ja["ticks"], jb["ticks"]) << e;
    EXPECT_TRUE(ja["replay"]["matches"].get<bool>()) << a.out;
  }
  const auto bad = run_avaloha("replay --check --dataset " + ds().string() + " --episode 7");
  EXPECT_EQ(bad.code, 2) << bad.out;
  EXPECT_NE(bad.out.find("has episodes 0..1"), std::string::npos) << bad.out;
  EXPECT_EQ(std::count(bad.out.begin(), bad.out.end(), '\n'), 1) << bad.out;
}

// An interruption between episodes leaves nothing under OUT and no partial folder; one that was
// killed (its partial folder left) is started clean by the next export.
TEST_F(LeRobotExport, AnInterruptedExportLeavesNothingThatLooksWholeAndAKilledOneStartsClean) {
  const auto out = *root_ / "interrupted";
  std::atomic<bool> stop{false};
  app::LeRobotExportRequest rq;
  rq.from = hdf5().string();
  rq.out = out.string();
  rq.video.codec = app::VideoCodec::kH264;
  rq.stop = &stop;
  const auto rep = app::export_lerobot(rq, [&](const app::LeRobotExportProgress&) { stop = true; });
  EXPECT_TRUE(rep.interrupted);
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(out.string() + ".partial"));
  // What a SIGKILL leaves: a partial folder with files in it.
  fs::create_directories(out.string() + ".partial/data/chunk-000");
  std::ofstream(out.string() + ".partial/data/chunk-000/file-000.parquet") << "torn";
  rq.stop = nullptr;
  const auto again = app::export_lerobot(rq);
  EXPECT_TRUE(again.restarted);
  EXPECT_FALSE(again.interrupted);
  EXPECT_EQ(app::read_lerobot_dataset(out.string()).episodes, 2);
}

TEST_F(LeRobotExport, BadInputIsOneLineNamingTheFlag) {
  const std::string from = " --from " + hdf5().string();
  struct Case {
    std::string args, says;
  };
  for (const Case& c :
       {Case{"--format parquet" + from + " --out /tmp/x_never", "--format 'parquet'"},
        Case{"--format lerobot --from /nonexistent --out /tmp/x_never", "--from /nonexistent"},
        Case{"--format lerobot" + from + " --out " + ds().string(), "exists"},
        Case{"--format lerobot --codec vp9" + from + " --out /tmp/x_never", "--codec 'vp9'"}}) {
    const auto r = run_avaloha("dataset export " + c.args);
    EXPECT_EQ(r.code, 2) << r.out;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << r.out;
    EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
  }
  const auto r = run_avaloha("dataset info " + hdf5().string());
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("no meta/info.json"), std::string::npos) << r.out;
}

// Recording live: a run that is discarded (or never finished) leaves the dataset byte for byte as
// it was; a kept one is appended as episode N with its rows after the dataset's.
std::map<std::string, std::string> folder_bytes(const fs::path& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file() && e.path().filename() != ".record.lock") {
      std::ifstream f(e.path(), std::ios::binary);
      out[e.path().lexically_relative(dir).string()] =
          std::string((std::istreambuf_iterator<char>(f)), {});
    }
  return out;
}

host::EpisodeInfo live_info(const fs::path& dir, int width, int height) {
  host::EpisodeInfo info;
  info.path = dir.string();
  info.task = "peg_insertion";
  info.fps = 25;
  info.backend = "sim";
  for (int j = 0; j < 21; ++j)
    info.joint_names.push_back("j" + std::to_string(j));
  for (const char* c : {"overhead_cam", "worms_eye_cam", "wrist_cam_left", "wrist_cam_right",
                        "zed_cam_left", "zed_cam_right"})
    info.cameras.push_back({c, width, height});
  info.extras = {{"all_qpos", 37}};
  return info;
}

TEST_F(LeRobotExport, ADiscardedLiveEpisodeLeavesTheDatasetAsItWasAndAKeptOneIsAppended) {
  const fs::path copy = *root_ / "live_discard";
  fs::remove_all(copy);
  fs::copy(live(), copy, fs::copy_options::recursive);
  const auto before = folder_bytes(copy);
  std::vector<std::uint8_t> rgb(96 * 128 * 3, 77);
  std::vector<hal::FrameView> frames(6);
  for (auto& f : frames) {
    f.rgb = rgb.data();
    f.width = 128;
    f.height = 96;
  }
  auto tick = [&](host::EpisodeWriter& w, std::int64_t t) {
    host::TickRecord r;
    r.tick = t;
    r.joints = 21;
    for (int j = 0; j < 21; ++j)
      r.position[static_cast<std::size_t>(j)] = 0.01 * static_cast<double>(t + j);
    r.frames = frames;
    w.on_tick(r);
  };
  {
    app::LeRobotRecorder rec(live_info(copy, 128, 96), {});
    for (int t = 0; t < 30; ++t)
      tick(rec, t);
    rec.discard();
  }
  { app::LeRobotRecorder never_finished(live_info(copy, 128, 96), {}); }
  EXPECT_EQ(folder_bytes(copy), before);
  app::LeRobotRecorder rec(live_info(copy, 128, 96), {});
  for (int t = 0; t < 30; ++t)
    tick(rec, t);
  ASSERT_TRUE(rec.finish()) << rec.error();
  EXPECT_EQ(rec.path(), copy.string() + "#2");
  const auto d = app::read_lerobot_dataset(copy.string());
  ASSERT_EQ(d.episodes, 3);
  EXPECT_EQ(d.episode_rows[2].from, d.episode_rows[1].to);
  EXPECT_EQ(d.episode_rows[2].length, 30);
  EXPECT_EQ(d.tasks.size(), 2u);  // "insert the peg", then this one's "peg_insertion"
  const auto e = app::read_lerobot_episode(d, 2);
  EXPECT_EQ(static_cast<float>(e.state[21 * 29 + 3]), static_cast<float>(0.01 * (29 + 3)));
}

TEST_F(LeRobotExport, AVectorFeatureOfIntegersReadsAsNumbersAndOneOfTextIsNamed) {
  // Another writer's action column as int64 lists (pyarrow writes flags so), then as text.
  const fs::path copy = *root_ / "int_columns";
  fs::remove_all(copy);
  fs::copy(ds(), copy, fs::copy_options::recursive);
  const auto d = app::read_lerobot_dataset(copy.string());
  const std::string file = d.data_file(d.episode_rows[0]);
  const parquet::Table original = parquet::read_file(file);
  const std::size_t col = original.index("action");
  parquet::Table t = original;
  t.columns[col].type = parquet::Physical::kInt64;
  auto& v = t.values[col];
  for (double x : v.reals)
    v.ints.push_back(std::llround(x * 1000));
  v.reals.clear();
  parquet::write_file(file, t);
  const auto e = app::read_lerobot_episode(d, 0);
  ASSERT_EQ(e.action_dim, 21);
  for (std::size_t k = 0; k < 5 * 21; ++k)
    EXPECT_EQ(e.action[k], static_cast<double>(std::llround(original.values[col].reals[k] * 1000)))
        << k;
  t.columns[col].type = parquet::Physical::kByteArray;
  t.columns[col].utf8 = true;
  for (std::int64_t i : v.ints)
    v.texts.push_back(std::to_string(i));
  v.ints.clear();
  parquet::write_file(file, t);
  try {
    app::read_lerobot_episode(d, 0);
    FAIL() << "a text column read as actions";
  } catch (const std::exception& err) {
    EXPECT_NE(std::string(err.what()).find("'action' holds text"), std::string::npos) << err.what();
  }
}

TEST_F(LeRobotExport, ALiveRecordingOfAnotherShapeIsRefusedNamingTheDataset) {
  const fs::path copy = *root_ / "live_other";
  fs::remove_all(copy);
  fs::copy(live(), copy, fs::copy_options::recursive);
  try {
    app::LeRobotRecorder rec(live_info(copy, 64, 48), {});
    FAIL() << "a 48x64 episode went into a 96x128 dataset";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find(copy.string()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("holds other features"), std::string::npos) << e.what();
  }
  auto odd = live_info(*root_ / "live_odd", 127, 96);
  EXPECT_THROW(app::LeRobotRecorder(odd, {}), std::exception);
  auto rate = live_info(*root_ / "live_rate", 128, 96);
  rate.fps = 1.0 / 0.03;
  EXPECT_THROW(app::LeRobotRecorder(rate, {}), std::exception);
}

// A crash at every step of recording and saving an episode (the process ends there, as a kill or
// a power cut would end it): the dataset before is still whole, and the next collect resumes to
// exactly the episodes wanted, each seed once.
class LiveCrash : public ::testing::TestWithParam<const char*> {};

TEST_P(LiveCrash, LosesAtMostTheEpisodeBeingRecordedAndTheNextRunPutsItRight) {
  const std::string step = GetParam();
  const fs::path dir = scratch("live_crash_" + step.substr(0, step.find(':')));
  const std::string collect =
      "collect --task peg_insertion --cameras 16x16 --format lerobot --out " + dir.string();
  ASSERT_EQ(run_avaloha(collect + " --episodes 1").code, 0);
  const auto crashed = run_command("AVALOHA_LEROBOT_CRASH_AT=" + step + " " AVALOHA_CLI_EXE " " +
                                   collect + " --episodes 2");
  ASSERT_EQ(crashed.code, 137) << crashed.out;
  // Before the episode's row is written, the dataset as it was reads whole even unrepaired;
  // after it, until the commit, the reader says what puts it right.
  const bool before_row =
      step == "tick:40" || step == "logged" || step == "videos" || step == "data";
  if (before_row) {
    EXPECT_EQ(app::read_lerobot_dataset(dir.string()).episodes, 1);
  } else if (step != "info") {
    const auto info = run_avaloha("dataset info " + dir.string());
    EXPECT_EQ(info.code, 2) << info.out;
    EXPECT_NE(info.out.find("avaloha recover " + dir.string()), std::string::npos) << info.out;
  }
  // `avaloha recover DIR` puts it right without recording again: the episode in only if it was
  // committed.
  const auto fixed = run_avaloha("recover --json " + dir.string());
  ASSERT_EQ(fixed.code, 0) << fixed.out;
  EXPECT_EQ(app::read_lerobot_dataset(dir.string()).episodes, step == "info" ? 2 : 1);
  EXPECT_FALSE(fs::exists(dir / ".avaloha_pending"));
  const auto again = run_avaloha(collect + " --episodes 2 --json");
  ASSERT_EQ(again.code, 0) << again.out;
  const auto d = app::read_lerobot_dataset(dir.string());
  ASSERT_EQ(d.episodes, 2);
  EXPECT_EQ(d.episode_rows[0].seed, 0);
  EXPECT_EQ(d.episode_rows[1].seed, 1);
  EXPECT_EQ(d.episode_rows[1].from, d.episode_rows[0].to);
  EXPECT_EQ(d.frames, d.episode_rows[1].to);
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    EXPECT_NE(e.path().extension(), ".partial") << e.path();
    EXPECT_NE(e.path().extension(), ".tmp") << e.path();
  }
  EXPECT_FALSE(fs::exists(dir / ".avaloha_pending"));
  // Every data row is where its index says (rule 3) after the repair.
  std::int64_t row = 0;
  for (const auto& f : sorted_files(dir / "data", ".parquet")) {
    const auto t = pq::read_file(f.string());
    for (const auto i : t.values[t.index("index")].ints)
      ASSERT_EQ(i, row++) << f;
  }
  EXPECT_EQ(row, d.frames);
  std::error_code ec;
  fs::remove_all(dir, ec);
}

INSTANTIATE_TEST_SUITE_P(AtEveryStep, LiveCrash,
                         ::testing::Values("tick:40", "logged", "videos", "data", "episode_row",
                                           "tasks", "stats", "info"),
                         [](const auto& param) {
                           std::string n = param.param;
                           n.erase(std::remove(n.begin(), n.end(), ':'), n.end());
                           n.erase(std::remove(n.begin(), n.end(), '_'), n.end());
                           return n;
                         });

}  // namespace
}  // namespace avaloha::testing
