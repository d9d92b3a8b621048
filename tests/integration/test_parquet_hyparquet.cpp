// What host/parquet writes, read by an independent reader: hyparquet (pure JavaScript, its own
// Thrift, RLE, dictionary, snappy and zstd code; tests/parquet, npm at test time only). Every
// codec, with and without the dictionary, across row groups: the same rows, types and metadata.
#include <gtest/gtest.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "parquet/parquet.hpp"
#include "support/run_cli.hpp"
#include "support/scratch.hpp"

namespace avaloha::testing {
namespace {

namespace pq = avaloha::parquet;
using json = nlohmann::json;

// stdout and stderr of a command line (run_cli.hpp).
std::string run(const std::string& cmd) {
  return run_command(cmd).out;
}

TEST(ParquetInterop, HyparquetReadsEveryCodecAndEncodingAsWritten) {
  const auto dir = scratch("parquet_hyparquet");
  pq::Table t;
  t.rows = 23;
  t.columns = {{"index", pq::Physical::kInt64},
               {"timestamp", pq::Physical::kFloat},
               {"next.done", pq::Physical::kBoolean},
               {"task_index", pq::Physical::kInt32},
               {"x", pq::Physical::kDouble},
               {"task", pq::Physical::kByteArray, true},
               {"action", pq::Physical::kFloat, false, true}};
  t.values.resize(t.columns.size());
  t.values[6].offsets.push_back(0);
  for (std::int64_t r = 0; r < t.rows; ++r) {
    t.values[0].ints.push_back(r + (std::int64_t{1} << 40));  // wider than 32 bits
    t.values[1].reals.push_back(static_cast<float>(r) / 30.0f);
    t.values[2].ints.push_back(r == t.rows - 1);
    t.values[3].ints.push_back(r % 4);
    t.values[4].reals.push_back(0.125 * static_cast<double>(r) - 1.0);
    t.values[5].texts.push_back(r % 3 ? "insert the peg" : "pour the tube");
    for (int k = 0; k < (r == 5 ? 0 : 4); ++k)
      t.values[6].reals.push_back(static_cast<float>(r * 4 + k) / 8.0f);
    t.values[6].offsets.push_back(static_cast<std::int64_t>(t.values[6].reals.size()));
  }
  t.metadata = {{"huggingface", R"({"info": {"features": {}}})"}};
  for (const auto codec : {pq::Codec::kUncompressed, pq::Codec::kSnappy, pq::Codec::kZstd})
    for (const bool dictionary : {false, true}) {
      pq::WriteOptions o;
      o.codec = codec;
      o.dictionary = dictionary;
      o.row_group_rows = 10;
      const auto path = dir / ("t" + std::to_string(static_cast<int>(codec)) +
                               std::to_string(dictionary) + ".parquet");
      pq::write_file(path.string(), t, o);
      const std::string out = run("node " AVALOHA_PARQUET_READER " " + path.string());
      const json j = json::parse(out, nullptr, false);
      ASSERT_FALSE(j.is_discarded()) << out;
      const std::string what = path.filename().string();
      ASSERT_EQ(j["num_rows"], t.rows) << what;
      EXPECT_EQ(j["schema"][5]["converted"], "UTF8") << what;
      EXPECT_EQ(j["schema"][6]["converted"], "LIST") << what;
      ASSERT_EQ(j["keyValue"].size(), 1u) << what;
      EXPECT_EQ(j["keyValue"][0][1], t.metadata[0].second) << what;
      ASSERT_EQ(j["rows"].size(), static_cast<std::size_t>(t.rows)) << what;
      for (std::int64_t r = 0; r < t.rows; ++r) {
        const json& row = j["rows"][static_cast<std::size_t>(r)];
        const auto i = static_cast<std::size_t>(r);
        EXPECT_EQ(row["index"], std::to_string(t.values[0].ints[i])) << what << " row " << r;
        EXPECT_EQ(row["timestamp"].get<double>(), t.values[1].reals[i]) << what << " row " << r;
        EXPECT_EQ(row["next.done"].get<bool>(), t.values[2].ints[i] != 0) << what << " row " << r;
        EXPECT_EQ(row["task_index"].get<std::int64_t>(), t.values[3].ints[i])
            << what << " row " << r;
        EXPECT_EQ(row["x"].get<double>(), t.values[4].reals[i]) << what << " row " << r;
        EXPECT_EQ(row["task"], t.values[5].texts[i]) << what << " row " << r;
        std::vector<double> action;
        for (auto k = t.values[6].offsets[i]; k < t.values[6].offsets[i + 1]; ++k)
          action.push_back(t.values[6].reals[static_cast<std::size_t>(k)]);
        EXPECT_EQ(row["action"].get<std::vector<double>>(), action) << what << " row " << r;
      }
    }
}

#ifdef AVALOHA_PARQUET_DUCKDB
// The other direction, with a second independent implementation: files DuckDB writes (its own
// C++ Parquet writer: dictionary encoding, snappy / zstd / uncompressed, row groups of 2048, and a
// table split over two files) read by host/parquet with every value equal to what DuckDB wrote.
TEST(ParquetInterop, FilesDuckDbWritesAreReadWithEveryValueEqual) {
  const auto dir = scratch("parquet_duckdb");
  const std::string out = run("node " AVALOHA_PARQUET_DUCKDB " write " + dir.string());
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  const auto& rows = j["rows"];
  ASSERT_EQ(rows.size(), 5000u);
  for (const auto& file : j["files"]) {
    const std::string path = file.get<std::string>();
    const auto t = pq::read_file(path);
    const bool split = path.find("episode_") != std::string::npos;
    const auto& index = t.values[t.index("index")].ints;
    ASSERT_EQ(index.size(), static_cast<std::size_t>(t.rows)) << path;
    if (!split) {
      EXPECT_EQ(t.rows, 5000) << path;
      EXPECT_EQ(t.row_groups.size(), 3u) << path;  // 2048 + 2048 + 904
    }
    const auto& state = t.values[t.index("observation.state")];
    const auto& action = t.values[t.index("action")];
    for (std::int64_t r = 0; r < t.rows; ++r) {
      const auto i = static_cast<std::size_t>(r);
      const json& want = rows[static_cast<std::size_t>(index[i])];
      const std::string what = path + " row " + std::to_string(r);
      EXPECT_EQ(std::to_string(index[i]), want["index"].get<std::string>()) << what;
      EXPECT_EQ(std::to_string(t.values[t.index("frame_index")].ints[i]),
                want["frame_index"].get<std::string>())
          << what;
      EXPECT_EQ(static_cast<float>(t.values[t.index("timestamp")].reals[i]),
                static_cast<float>(want["timestamp"].get<double>()))
          << what;
      EXPECT_EQ(t.values[t.index("x")].reals[i], want["x"].get<double>()) << what;
      EXPECT_EQ(t.values[t.index("task")].texts[i], want["task"].get<std::string>()) << what;
      ASSERT_EQ(state.offsets[i + 1] - state.offsets[i], 14) << what;
      for (int k = 0; k < 14; ++k) {
        EXPECT_EQ(static_cast<float>(state.reals[static_cast<std::size_t>(state.offsets[i] + k)]),
                  static_cast<float>(want["observation.state"][k].get<double>()))
            << what;
        EXPECT_EQ(static_cast<float>(action.reals[static_cast<std::size_t>(action.offsets[i] + k)]),
                  static_cast<float>(want["action"][k].get<double>()))
            << what;
      }
    }
  }
}
#endif

}  // namespace
}  // namespace avaloha::testing
