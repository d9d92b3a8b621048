// The writer: a file as pyarrow writes one for these columns (nullable scalars, three-level
// nullable lists, PLAIN values with RLE levels in v1 data pages, optional dictionary pages for
// strings), so that any Parquet reader, LeRobot's included, reads it as pyarrow's own.
#include <unistd.h>
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>

#include "bytes.hpp"

namespace avaloha::parquet {

namespace fmt = avaloha::parquet::format;
using namespace detail;

std::size_t Table::index(const std::string& name) const {
  for (std::size_t i = 0; i < columns.size(); ++i)
    if (columns[i].name == name) return i;
  throw ParquetError("no column '" + name + "'");
}

namespace {

fmt::Type::type physical(Physical p) {
  switch (p) {
    case Physical::kBoolean:
      return fmt::Type::BOOLEAN;
    case Physical::kInt32:
      return fmt::Type::INT32;
    case Physical::kInt64:
      return fmt::Type::INT64;
    case Physical::kFloat:
      return fmt::Type::FLOAT;
    case Physical::kDouble:
      return fmt::Type::DOUBLE;
    case Physical::kByteArray:
      return fmt::Type::BYTE_ARRAY;
  }
  return fmt::Type::DOUBLE;
}

fmt::CompressionCodec::type codec_of(Codec c) {
  return c == Codec::kZstd     ? fmt::CompressionCodec::ZSTD
         : c == Codec::kSnappy ? fmt::CompressionCodec::SNAPPY
                               : fmt::CompressionCodec::UNCOMPRESSED;
}

void check(const Table& t) {
  if (t.values.size() != t.columns.size())
    throw ParquetError("a table of " + std::to_string(t.columns.size()) + " columns has " +
                       std::to_string(t.values.size()) + " value columns");
  for (std::size_t c = 0; c < t.columns.size(); ++c) {
    const Column& col = t.columns[c];
    const ColumnValues& v = t.values[c];
    const std::size_t n = col.type == Physical::kByteArray ? v.texts.size()
                          : col.type == Physical::kFloat || col.type == Physical::kDouble
                              ? v.reals.size()
                              : v.ints.size();
    if (n != v.size())
      throw ParquetError("column '" + col.name + "' holds values of another kind than its type");
    if (col.list) {
      if (col.depth < 1 || col.depth > 8 ||
          v.inner.size() != static_cast<std::size_t>(col.depth - 1))
        throw ParquetError("list column '" + col.name + "' of depth " + std::to_string(col.depth) +
                           " needs " + std::to_string(std::max(0, col.depth - 1)) +
                           " inner offset levels (depth 1..8)");
      // Each level's offsets: one more than the lists above it hold items, from 0 up to the
      // count of the level below (the values at the last).
      std::size_t lists = static_cast<std::size_t>(t.rows);
      for (int k = 0; k < col.depth; ++k) {
        const auto& o = k == 0 ? v.offsets : v.inner[static_cast<std::size_t>(k - 1)];
        const std::size_t items =
            k + 1 < col.depth ? v.inner[static_cast<std::size_t>(k)].size() - 1 : n;
        if (k + 1 < col.depth && v.inner[static_cast<std::size_t>(k)].empty())
          throw ParquetError("list column '" + col.name + "': an inner level without offsets");
        if (o.size() != lists + 1 || o.front() != 0 || o.back() != static_cast<std::int64_t>(items))
          throw ParquetError("list column '" + col.name + "' level " + std::to_string(k) +
                             " needs " + std::to_string(lists + 1) + " offsets from 0 to " +
                             std::to_string(items));
        for (std::size_t r = 1; r < o.size(); ++r)
          if (o[r] < o[r - 1])
            throw ParquetError("list column '" + col.name + "': offsets go down at row " +
                               std::to_string(r - 1));
        lists = items;
      }
    } else if (n != static_cast<std::size_t>(t.rows)) {
      throw ParquetError("column '" + col.name + "' has " + std::to_string(n) + " values for " +
                         std::to_string(t.rows) + " rows");
    }
  }
}

// The PLAIN bytes of values [from, to) of a column.
std::string plain(const Column& col, const ColumnValues& v, std::size_t from, std::size_t to) {
  std::string out;
  switch (col.type) {
    case Physical::kBoolean: {
      out.assign((to - from + 7) / 8, '\0');
      for (std::size_t i = from; i < to; ++i)
        if (v.ints[i])
          out[(i - from) / 8] = static_cast<char>(out[(i - from) / 8] | (1 << ((i - from) % 8)));
      break;
    }
    case Physical::kInt32:
      for (std::size_t i = from; i < to; ++i)
        put_le(out, static_cast<std::int32_t>(v.ints[i]));
      break;
    case Physical::kInt64:
      for (std::size_t i = from; i < to; ++i)
        put_le(out, v.ints[i]);
      break;
    case Physical::kFloat:
      for (std::size_t i = from; i < to; ++i)
        put_le(out, static_cast<float>(v.reals[i]));
      break;
    case Physical::kDouble:
      for (std::size_t i = from; i < to; ++i)
        put_le(out, v.reals[i]);
      break;
    case Physical::kByteArray:
      for (std::size_t i = from; i < to; ++i) {
        put_le(out, static_cast<std::uint32_t>(v.texts[i].size()));
        out += v.texts[i];
      }
      break;
  }
  return out;
}

// A page: its header, then its (compressed) body.
std::string page(fmt::PageHeader h, std::string_view body, Codec codec, std::int64_t& raw_total) {
  const std::string packed = compress(body, codec);
  h.__set_uncompressed_page_size(static_cast<std::int32_t>(body.size()));
  h.__set_compressed_page_size(static_cast<std::int32_t>(packed.size()));
  std::string out = serialize(h);
  raw_total += static_cast<std::int64_t>(out.size() + body.size());
  return out + packed;
}

// One column chunk of rows [r0, r1): an optional dictionary page and one v1 data page.
fmt::ColumnChunk chunk(const Column& col, const ColumnValues& v, std::int64_t r0, std::int64_t r1,
                       const WriteOptions& o, std::string& file) {
  // The values of rows [r0, r1): through every level's offsets down to the values.
  std::size_t from = static_cast<std::size_t>(r0), to = static_cast<std::size_t>(r1);
  for (int k = 0; col.list && k < col.depth; ++k) {
    const auto& off = k == 0 ? v.offsets : v.inner[static_cast<std::size_t>(k - 1)];
    from = static_cast<std::size_t>(off[from]);
    to = static_cast<std::size_t>(off[to]);
  }
  // Levels: a scalar is optional (def 1). A list of depth d is d times optional group /
  // repeated group, then an optional element: def 2d + 1 for a value, 2k + 1 for an empty list at
  // level k; the rep level says at which level a new list begins (0: a new row).
  std::vector<std::uint32_t> rep, def;
  if (col.list) {
    const int d = col.depth;
    auto emit = [&](auto&& self, int k, std::int64_t list, std::uint32_t r) -> void {
      const auto& off = k == 0 ? v.offsets : v.inner[static_cast<std::size_t>(k - 1)];
      const std::int64_t a = off[static_cast<std::size_t>(list)],
                         b = off[static_cast<std::size_t>(list) + 1];
      if (a == b) {
        rep.push_back(r);
        def.push_back(static_cast<std::uint32_t>(2 * k + 1));
        return;
      }
      for (std::int64_t i = a; i < b; ++i) {
        const std::uint32_t ri = i == a ? r : static_cast<std::uint32_t>(k + 1);
        if (k + 1 == d) {
          rep.push_back(ri);
          def.push_back(static_cast<std::uint32_t>(2 * d + 1));
        } else {
          self(self, k + 1, i, ri);
        }
      }
    };
    for (std::int64_t r = r0; r < r1; ++r)
      emit(emit, 0, r, 0);
  } else {
    def.assign(to - from, 1);
  }
  const int max_def = col.list ? 2 * col.depth + 1 : 1;
  // v1: each level stream behind its 4-byte length, inside the compressed body; v2: the streams
  // bare and uncompressed before the (compressed) values, their lengths in the header.
  const std::string rep_levels =
      col.list ? encode_hybrid(rep, bit_width(static_cast<std::uint64_t>(col.depth)))
               : std::string();
  const std::string def_levels = encode_hybrid(def, bit_width(static_cast<std::uint64_t>(max_def)));
  std::string body;
  if (!o.page_v2) {
    if (col.list) {
      put_le(body, static_cast<std::uint32_t>(rep_levels.size()));
      body += rep_levels;
    }
    put_le(body, static_cast<std::uint32_t>(def_levels.size()));
    body += def_levels;
  }

  fmt::ColumnMetaData md;
  md.__set_type(physical(col.type));
  std::vector<std::string> path{col.name};
  for (int k = 0; col.list && k < col.depth; ++k) {
    path.push_back("list");
    path.push_back("element");
  }
  md.__set_path_in_schema(path);
  md.__set_codec(codec_of(o.codec));
  md.__set_num_values(static_cast<std::int64_t>(def.size()));
  std::int64_t raw = 0;
  const auto start = static_cast<std::int64_t>(file.size());
  fmt::Encoding::type value_encoding = fmt::Encoding::PLAIN;
  if (o.dictionary && col.type == Physical::kByteArray) {
    std::map<std::string, std::uint32_t> ids;
    ColumnValues dict;
    std::vector<std::uint32_t> index;
    for (std::size_t i = from; i < to; ++i) {
      const auto [it, fresh] =
          ids.emplace(v.texts[i], static_cast<std::uint32_t>(dict.texts.size()));
      if (fresh) dict.texts.push_back(v.texts[i]);
      index.push_back(it->second);
    }
    fmt::PageHeader dh;
    dh.__set_type(fmt::PageType::DICTIONARY_PAGE);
    fmt::DictionaryPageHeader d;
    d.__set_num_values(static_cast<std::int32_t>(dict.texts.size()));
    d.__set_encoding(fmt::Encoding::PLAIN);
    dh.__set_dictionary_page_header(d);
    md.__set_dictionary_page_offset(start);
    file += page(dh, plain(col, dict, 0, dict.texts.size()), o.codec, raw);
    const int w = bit_width(dict.texts.empty() ? 0 : dict.texts.size() - 1);
    body.push_back(static_cast<char>(w));
    body += encode_hybrid(index, w);
    value_encoding = fmt::Encoding::RLE_DICTIONARY;
  } else {
    body += plain(col, v, from, to);
  }
  fmt::PageHeader ph;
  md.__set_data_page_offset(static_cast<std::int64_t>(file.size()));
  if (o.page_v2) {
    ph.__set_type(fmt::PageType::DATA_PAGE_V2);
    fmt::DataPageHeaderV2 dp;
    dp.__set_num_values(static_cast<std::int32_t>(def.size()));
    dp.__set_num_nulls(
        static_cast<std::int32_t>(std::count_if(def.begin(), def.end(), [&](std::uint32_t d) {
          return d != static_cast<std::uint32_t>(max_def);
        })));
    dp.__set_num_rows(static_cast<std::int32_t>(r1 - r0));
    dp.__set_encoding(value_encoding);
    dp.__set_definition_levels_byte_length(static_cast<std::int32_t>(def_levels.size()));
    dp.__set_repetition_levels_byte_length(static_cast<std::int32_t>(rep_levels.size()));
    dp.__set_is_compressed(o.codec != Codec::kUncompressed);
    ph.__set_data_page_header_v2(dp);
    const std::string packed = compress(body, o.codec);
    const std::string levels = rep_levels + def_levels;
    ph.__set_uncompressed_page_size(static_cast<std::int32_t>(levels.size() + body.size()));
    ph.__set_compressed_page_size(static_cast<std::int32_t>(levels.size() + packed.size()));
    const std::string header = serialize(ph);
    raw += static_cast<std::int64_t>(header.size() + levels.size() + body.size());
    file += header + levels + packed;
  } else {
    ph.__set_type(fmt::PageType::DATA_PAGE);
    fmt::DataPageHeader dp;
    dp.__set_num_values(static_cast<std::int32_t>(def.size()));
    dp.__set_encoding(value_encoding);
    dp.__set_definition_level_encoding(fmt::Encoding::RLE);
    dp.__set_repetition_level_encoding(fmt::Encoding::RLE);
    ph.__set_data_page_header(dp);
    file += page(ph, body, o.codec, raw);
  }
  md.__set_encodings(
      value_encoding == fmt::Encoding::PLAIN
          ? std::vector<fmt::Encoding::type>{fmt::Encoding::PLAIN, fmt::Encoding::RLE}
          : std::vector<fmt::Encoding::type>{fmt::Encoding::PLAIN, fmt::Encoding::RLE,
                                             fmt::Encoding::RLE_DICTIONARY});
  md.__set_total_uncompressed_size(raw);
  md.__set_total_compressed_size(static_cast<std::int64_t>(file.size()) - start);
  fmt::ColumnChunk cc;
  cc.__set_file_offset(start);
  cc.__set_meta_data(md);
  return cc;
}

std::vector<fmt::SchemaElement> schema_of(const Table& t) {
  std::vector<fmt::SchemaElement> s;
  fmt::SchemaElement root;
  root.__set_name("schema");
  root.__set_num_children(static_cast<std::int32_t>(t.columns.size()));
  s.push_back(root);
  for (const Column& col : t.columns) {
    fmt::SchemaElement leaf;
    leaf.__set_type(physical(col.type));
    leaf.__set_repetition_type(fmt::FieldRepetitionType::OPTIONAL);
    if (col.utf8) {
      leaf.__set_converted_type(fmt::ConvertedType::UTF8);
      fmt::LogicalType lt;
      lt.__set_STRING(fmt::StringType());
      leaf.__set_logicalType(lt);
    }
    if (!col.list) {
      leaf.__set_name(col.name);
      s.push_back(leaf);
      continue;
    }
    // depth times: optional group (LIST) { repeated group list { ... } }, then the element.
    for (int k = 0; k < col.depth; ++k) {
      fmt::SchemaElement outer;
      outer.__set_name(k == 0 ? col.name : "element");
      outer.__set_repetition_type(fmt::FieldRepetitionType::OPTIONAL);
      outer.__set_num_children(1);
      outer.__set_converted_type(fmt::ConvertedType::LIST);
      fmt::LogicalType lt;
      lt.__set_LIST(fmt::ListType());
      outer.__set_logicalType(lt);
      fmt::SchemaElement mid;
      mid.__set_name("list");
      mid.__set_repetition_type(fmt::FieldRepetitionType::REPEATED);
      mid.__set_num_children(1);
      s.push_back(outer);
      s.push_back(mid);
    }
    leaf.__set_name("element");
    s.push_back(leaf);
  }
  return s;
}

}  // namespace

std::string write_bytes(const Table& t, const WriteOptions& o) {
  check(t);
  if (o.row_group_rows < 1) throw ParquetError("row_group_rows must be at least 1");
  std::int64_t grouped = 0;
  for (const std::int64_t n : o.row_groups) {
    if (n < 1) throw ParquetError("row_groups: every row group needs at least one row");
    grouped += n;
  }
  if (!o.row_groups.empty() && grouped != t.rows)
    throw ParquetError("row_groups add up to " + std::to_string(grouped) + " rows, the table has " +
                       std::to_string(t.rows));
  std::string file = "PAR1";
  fmt::FileMetaData meta;
  meta.__set_version(1);
  meta.__set_schema(schema_of(t));
  meta.__set_num_rows(t.rows);
  meta.__set_created_by("avaloha parquet (host/parquet)");
  std::vector<fmt::RowGroup> groups;
  for (std::int64_t r0 = 0; r0 < t.rows || (r0 == 0 && groups.empty() && t.rows == 0);) {
    const std::int64_t r1 = o.row_groups.empty() ? std::min(t.rows, r0 + o.row_group_rows)
                                                 : r0 + o.row_groups[groups.size()];
    fmt::RowGroup g;
    g.__set_num_rows(r1 - r0);
    g.__set_file_offset(static_cast<std::int64_t>(file.size()));
    std::int64_t raw = 0;
    const auto start = static_cast<std::int64_t>(file.size());
    std::vector<fmt::ColumnChunk> chunks;
    for (std::size_t c = 0; c < t.columns.size(); ++c) {
      chunks.push_back(chunk(t.columns[c], t.values[c], r0, r1, o, file));
      raw += chunks.back().meta_data.total_uncompressed_size;
    }
    g.__set_columns(chunks);
    g.__set_total_byte_size(raw);
    g.__set_total_compressed_size(static_cast<std::int64_t>(file.size()) - start);
    g.__set_ordinal(static_cast<std::int16_t>(groups.size()));
    groups.push_back(g);
    if (r1 == r0) break;  // an empty table: one empty row group
    r0 = r1;
  }
  meta.__set_row_groups(groups);
  if (!t.metadata.empty()) {
    std::vector<fmt::KeyValue> kv;
    for (const auto& [k, v] : t.metadata) {
      fmt::KeyValue e;
      e.__set_key(k);
      e.__set_value(v);
      kv.push_back(e);
    }
    meta.__set_key_value_metadata(kv);
  }
  const std::string footer = serialize(meta);
  file += footer;
  put_le(file, static_cast<std::uint32_t>(footer.size()));
  file += "PAR1";
  return file;
}

void write_file(const std::string& path, const Table& t, const WriteOptions& o) {
  const std::string bytes = write_bytes(t, o);
  const std::string tmp = path + ".partial";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    f.flush();
    if (!f) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw ParquetError("could not write " + path + " (disk full?)");
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw ParquetError("could not move " + tmp + " to " + path + ": " + ec.message());
}

}  // namespace avaloha::parquet
