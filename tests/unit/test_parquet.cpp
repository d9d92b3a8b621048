// The Parquet library on its own: every supported type and list column written and read back
// exactly, across row groups, codecs and the dictionary encoding; and damaged or unsupported files
// refused by name, never a crash.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>

#include "bytes.hpp"  // host/parquet/src: the level encoding itself
#include "parquet/parquet.hpp"

namespace avaloha::testing {
namespace {

namespace pq = avaloha::parquet;

// index (int64), timestamp (float), a flag (boolean), a count (int32), x (double), task (string),
// state (a list of 3 floats; row 4's list is empty).
pq::Table sample(std::int64_t rows) {
  pq::Table t;
  t.rows = rows;
  t.columns = {{"index", pq::Physical::kInt64},
               {"timestamp", pq::Physical::kFloat},
               {"flag", pq::Physical::kBoolean},
               {"count", pq::Physical::kInt32},
               {"x", pq::Physical::kDouble},
               {"task", pq::Physical::kByteArray, true},
               {"observation.state", pq::Physical::kFloat, false, true}};
  t.values.resize(t.columns.size());
  t.values[6].offsets.push_back(0);
  for (std::int64_t r = 0; r < rows; ++r) {
    t.values[0].ints.push_back(r * 1'000'000'007LL);
    t.values[1].reals.push_back(static_cast<float>(r) / 50.0f);
    t.values[2].ints.push_back(r % 3 == 0);
    t.values[3].ints.push_back(-static_cast<std::int32_t>(r));
    t.values[4].reals.push_back(std::sin(0.1 * static_cast<double>(r)));
    t.values[5].texts.push_back(r % 2 ? "insert the peg" : "thread the needle");
    if (r != 4)
      for (int k = 0; k < 3; ++k)
        t.values[6].reals.push_back(static_cast<float>(r + k) * 0.5f);
    t.values[6].offsets.push_back(static_cast<std::int64_t>(t.values[6].reals.size()));
  }
  t.metadata = {{"huggingface", "{\"info\": 1}"}};
  return t;
}

void expect_same(const pq::Table& a, const pq::Table& b, const std::string& what) {
  ASSERT_EQ(a.rows, b.rows) << what;
  ASSERT_EQ(a.columns.size(), b.columns.size()) << what;
  for (std::size_t c = 0; c < a.columns.size(); ++c) {
    EXPECT_EQ(a.columns[c].name, b.columns[c].name) << what;
    EXPECT_EQ(a.columns[c].type, b.columns[c].type) << what << " " << a.columns[c].name;
    EXPECT_EQ(a.columns[c].utf8, b.columns[c].utf8) << what << " " << a.columns[c].name;
    EXPECT_EQ(a.columns[c].list, b.columns[c].list) << what << " " << a.columns[c].name;
    EXPECT_EQ(a.values[c].ints, b.values[c].ints) << what << " " << a.columns[c].name;
    EXPECT_EQ(a.values[c].reals, b.values[c].reals) << what << " " << a.columns[c].name;
    EXPECT_EQ(a.values[c].texts, b.values[c].texts) << what << " " << a.columns[c].name;
    EXPECT_EQ(a.values[c].offsets, b.values[c].offsets) << what << " " << a.columns[c].name;
  }
  EXPECT_EQ(a.metadata, b.metadata) << what;
}

TEST(Parquet, EveryTypeAndListReadsBackExactlyWithEveryCodecRowGroupSizeDictionaryAndPageVersion) {
  const pq::Table t = sample(37);
  for (const auto codec : {pq::Codec::kUncompressed, pq::Codec::kSnappy, pq::Codec::kZstd})
    for (const std::int64_t group : {1, 5, 37, 100})
      for (const bool dictionary : {false, true})
        for (const bool v2 : {false, true}) {
          pq::WriteOptions o;
          o.codec = codec;
          o.row_group_rows = group;
          o.dictionary = dictionary;
          o.page_v2 = v2;
          const std::string bytes = pq::write_bytes(t, o);
          expect_same(t, pq::read_bytes(bytes, "mem"),
                      "codec " + std::to_string(static_cast<int>(codec)) + " groups of " +
                          std::to_string(group) + (dictionary ? " dictionary" : "") +
                          (v2 ? " v2" : ""));
        }
}

TEST(Parquet, RowGroupsOfGivenSizesAreWrittenAsGivenAndBadSizesRefused) {
  const auto t = sample(23);
  pq::WriteOptions o;
  o.row_groups = {5, 1, 17};  // one an episode, as LeRobot's data files
  const auto back = pq::read_bytes(pq::write_bytes(t, o), "groups");
  expect_same(t, back, "row groups 5 1 17");
  EXPECT_EQ(back.row_groups, (std::vector<std::int64_t>{5, 1, 17}));
  for (const std::vector<std::int64_t>& bad :
       {std::vector<std::int64_t>{5, 17}, std::vector<std::int64_t>{23, 0},
        std::vector<std::int64_t>{24}}) {
    o.row_groups = bad;
    EXPECT_THROW(pq::write_bytes(t, o), pq::ParquetError);
  }
}

TEST(Parquet, ListsOfListsAreWrittenNestedAndReadBackFlattened) {
  // LeRobot's image statistics: per row a 3x1x1 list of lists of lists; and a ragged 2-level
  // column with empty inner and outer lists.
  pq::Table t;
  t.rows = 4;
  t.columns = {{"stats/img/mean", pq::Physical::kDouble, false, true, 3},
               {"ragged", pq::Physical::kInt64, false, true, 2}};
  t.values.resize(2);
  auto& img = t.values[0];
  img.inner.resize(2);
  img.offsets = {0};
  img.inner[0] = {0};
  img.inner[1] = {0};
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 3; ++c) {
      img.reals.push_back(0.25 * r + c);
      img.inner[1].push_back(static_cast<std::int64_t>(img.reals.size()));
      img.inner[0].push_back(static_cast<std::int64_t>(img.inner[1].size()) - 1);
    }
    img.offsets.push_back(static_cast<std::int64_t>(img.inner[0].size()) - 1);
  }
  auto& rg = t.values[1];
  rg.inner.resize(1);
  // rows: [[1, 2], []], [], [[3]], [[], [4, 5, 6]]
  rg.offsets = {0, 2, 2, 3, 5};
  rg.inner[0] = {0, 2, 2, 3, 3, 6};
  rg.ints = {1, 2, 3, 4, 5, 6};
  for (const auto codec : {pq::Codec::kUncompressed, pq::Codec::kZstd})
    for (const bool v2 : {false, true}) {
      pq::WriteOptions o;
      o.codec = codec;
      o.page_v2 = v2;
      o.row_groups = {1, 3};
      const auto back = pq::read_bytes(pq::write_bytes(t, o), "nested");
      ASSERT_EQ(back.rows, 4);
      EXPECT_EQ(back.values[0].reals, img.reals);
      EXPECT_EQ(back.values[0].offsets, (std::vector<std::int64_t>{0, 3, 6, 9, 12}));
      EXPECT_EQ(back.values[1].ints, rg.ints);
      EXPECT_EQ(back.values[1].offsets, (std::vector<std::int64_t>{0, 2, 2, 3, 6}));
    }
  // Offsets that do not nest are refused before anything is written.
  auto bad = t;
  bad.values[1].inner[0].back() = 5;
  EXPECT_THROW(pq::write_bytes(bad, {}), pq::ParquetError);
  bad = t;
  bad.values[0].inner.pop_back();
  EXPECT_THROW(pq::write_bytes(bad, {}), pq::ParquetError);
}

TEST(Parquet, AnEmptyTableAndAFileOnDiskReadBack) {
  const pq::Table empty = sample(0);
  expect_same(empty, pq::read_bytes(pq::write_bytes(empty), "mem"), "empty");
  const std::string path =
      ::testing::TempDir() + "/avaloha_parquet_" + std::to_string(::getpid()) + ".parquet";
  pq::write_file(path, sample(12));
  expect_same(sample(12), pq::read_file(path), path);
  std::remove(path.c_str());
  EXPECT_THROW(pq::read_file(path), pq::ParquetError);
}

TEST(Parquet, RaggedOrMistypedColumnsAreRefusedBeforeAnythingIsWritten) {
  pq::Table t = sample(5);
  t.values[0].ints.pop_back();
  try {
    pq::write_bytes(t);
    FAIL() << "a short column was written";
  } catch (const pq::ParquetError& e) {
    EXPECT_NE(std::string(e.what()).find("'index'"), std::string::npos) << e.what();
  }
  t = sample(5);
  t.values[6].offsets[2] = 1;  // offsets going down
  EXPECT_THROW(pq::write_bytes(t), pq::ParquetError);
  t = sample(5);
  t.values[1].ints.push_back(1);  // an integer in a float column
  EXPECT_THROW(pq::write_bytes(t), pq::ParquetError);
}

TEST(Parquet, EveryTruncationAndThousandsOfFlippedBytesAreRefusedNeverACrash) {
  pq::WriteOptions o;
  o.row_group_rows = 7;
  o.dictionary = true;
  const std::string good = pq::write_bytes(sample(20), o);
  for (std::size_t n = 0; n < good.size(); ++n)
    EXPECT_THROW(pq::read_bytes(good.substr(0, n), "cut"), pq::ParquetError) << n;
  std::mt19937 rng(7);  // seeded: the same flips every run
  int refused = 0, read = 0;
  for (int k = 0; k < 3000; ++k) {
    std::string bad = good;
    const std::size_t at = rng() % bad.size();
    bad[at] = static_cast<char>(bad[at] ^ static_cast<char>(1 << (rng() % 8)));
    try {
      pq::read_bytes(bad, "flipped");
      ++read;  // a flip inside a value reads as another value
    } catch (const pq::ParquetError&) {
      ++refused;
    }
  }
  std::printf("[ flips ] %d refused, %d read as other values, 0 crashes\n", refused, read);
  EXPECT_GT(refused, 100);
}

// ULEB128 of a run header, as the hybrid encoding stores it.
std::string uleb(std::uint64_t v) {
  std::string out;
  for (; v >= 0x80; v >>= 7)
    out.push_back(static_cast<char>((v & 0x7F) | 0x80));
  out.push_back(static_cast<char>(v));
  return out;
}

TEST(Parquet, BitPackedRunsDecodeAndARunCountThatWouldWrapIsRefused) {
  namespace d = pq::detail;
  // 10 values of width 3 bit-packed in two groups (16 slots, the last 6 padding).
  std::vector<std::uint32_t> want = {1, 2, 3, 4, 5, 6, 7, 0, 1, 2};
  std::string packed(6, '\0');
  for (std::size_t i = 0; i < want.size(); ++i)
    for (int b = 0; b < 3; ++b)
      if (want[i] >> b & 1) packed[(3 * i + b) / 8] |= static_cast<char>(1 << ((3 * i + b) % 8));
  EXPECT_EQ(d::decode_hybrid(uleb(2 << 1 | 1) + packed, 3, want.size(), "levels"), want);
  // The writer's RLE runs read back.
  EXPECT_EQ(d::decode_hybrid(d::encode_hybrid(want, 3), 3, want.size(), "levels"), want);
  // A run that promises a group more than the values still to come, its bytes there (DuckDB
  // pads so): the values past the count are not read, as Arrow reads them.
  EXPECT_EQ(d::decode_hybrid(uleb(3 << 1 | 1) + packed + std::string(3, '\x7f'), 3, want.size(),
                             "levels"),
            want);
  // 2^61 + 1 groups of width 8 would be 2^64 + 8 bytes: once wrapped, the 8 bytes that are there
  // and an RLE run would have read as 10 values.
  for (const std::uint64_t groups :
       {(std::uint64_t{1} << 61) + 1, std::uint64_t{1} << 62, std::uint64_t{3}})
    EXPECT_THROW(d::decode_hybrid(uleb(groups << 1 | 1) + std::string(8, '\x01') + "\x04\x07", 8,
                                  10, "levels"),
                 pq::ParquetError)
        << groups;
}

}  // namespace
}  // namespace avaloha::testing
