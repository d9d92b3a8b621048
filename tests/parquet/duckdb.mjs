// DuckDB (its own Parquet reader and writer, C++; @duckdb/node-api, test time only) as a second
// independent implementation:
//   node duckdb.mjs read FILE        the file's schema and every row, as DuckDB reads them (JSON)
//   node duckdb.mjs write DIR        LeRobot-shaped tables written by DuckDB: dictionary
//                                    encoding, snappy / zstd / uncompressed, row groups of 2048
//                                    and files; prints the files and their rows as written (JSON)
import { DuckDBInstance } from '@duckdb/node-api'

const [mode, arg] = process.argv.slice(2)
const db = await DuckDBInstance.create(':memory:')
const c = await db.connect()
const q = (sql) => c.runAndReadAll(sql)
const rowsOf = async (sql) => (await q(sql)).getRowObjectsJson()
const lit = (s) => `'${s.replaceAll("'", "''")}'`

if (mode === 'read') {
  const schema = (await rowsOf(`describe select * from read_parquet(${lit(arg)})`))
    .map((r) => [r.column_name, r.column_type])
  const rows = await rowsOf(`select * from read_parquet(${lit(arg)})`)
  const meta = await rowsOf(`select count(*) as row_groups from parquet_metadata(${lit(arg)}) where column_id = 0`)
  console.log(JSON.stringify({ schema, rows, row_groups: Number(meta[0].row_groups) }))
} else if (mode === 'write') {
  // 5000 frames (DuckDB's row groups are whole vectors of 2048 rows) of a 14-joint robot: list<float> state and action, float timestamps, int64
  // indices, a repeated string (dictionary-encoded), a double; values exact in float32.
  await q(`create table t as select
      i::bigint as "index",
      (i % 2500)::bigint as frame_index,
      (i // 2500)::bigint as episode_index,
      ((i % 2500) / 50)::float as "timestamp",
      list_transform(range(14), k -> ((i * 14 + k) / 64.0)::float) as "observation.state",
      list_transform(range(14), k -> (-(i * 14 + k) / 32.0)::float) as action,
      (case when i % 3 = 0 then 'insert the peg' else 'pour the tube' end) as task,
      (i * 0.125 - 3.0)::double as x
    from range(5000) r(i)`)
  const files = []
  for (const codec of ['snappy', 'zstd', 'uncompressed']) {
    const f = `${arg}/duckdb_${codec}.parquet`
    await q(`copy t to ${lit(f)} (format parquet, compression ${codec}, row_group_size 2048)`)
    files.push(f)
  }
  // Several files, one an episode, as LeRobot's data folder can hold.
  for (const e of [0, 1]) {
    const f = `${arg}/duckdb_episode_${e}.parquet`
    await q(`copy (select * from t where episode_index = ${e} order by "index") to ${lit(f)} (format parquet, compression zstd, row_group_size 2048)`)
    files.push(f)
  }
  const rows = await rowsOf('select * from t order by "index"')
  console.log(JSON.stringify({ files, rows }))
} else {
  console.error('usage: node duckdb.mjs read FILE | write DIR')
  process.exit(2)
}
