// Benchmark: the headset path on loopback, both eyes 1280x720 at 30 fps (a synthetic panning
// texture, tools/configs/bench_teleop_browser.json) on firmware-sim's buses at 50 Hz, against
// Debian's chromium (headless, software decode) in desktop mode. Rounds alternate H.264 and VP8
// in one run; each round is a fresh `avaloha teleop --browser` and page, measured for --seconds
// after the episode starts. Prints every round, then per codec the median of the rounds' p50 / p99
// with the spread (min..max) and the ratio to its reference: capture -> decoded against 50 ms
// (the low end of published WebRTC teleop over Wi-Fi), pose sent -> bus write against one control
// period (20 ms).
//
// --variants picks what alternates (default h264,h264-jitter,vp8); a variant may name the loop
// too, CODEC@serialHZ or CODEC@parallelHZ (the buses one after another or in parallel, at that
// rate), e.g. --variants h264@serial50,h264@parallel50,h264@parallel200 (issue 33).
//
//   node tests/bench/bench_browser.mjs [--rounds 3] [--seconds 15] [--variants LIST] [--json]
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import { createRequire } from 'node:module';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const require = createRequire(path.join(root, 'tests/browser/package.json'));
const { chromium } = require('playwright-core');

const args = process.argv.slice(2);
const opt = (n, d) => { const i = args.indexOf(n); return i < 0 ? d : args[i + 1]; };
const rounds = Number(opt('--rounds', 3));
const seconds = Number(opt('--seconds', 15));
// Variants: H.264 as the page runs it (no jitter buffer beyond decoding), H.264 with the
// browser's default jitter buffer (what the hint buys), VP8.
const codecs = opt('--variants', 'h264,h264-jitter,vp8').split(',');
const codecOf = (v) => v.split('@')[0].split('-')[0];
const jitterOf = (v) => v.split('@')[0].endsWith('-jitter');
const exe = path.join(root, 'build/bin/avaloha');
const baseConfig = path.join(root, 'tools/configs/bench_teleop_browser.json');
const scratch = fs.mkdtempSync(path.join(os.tmpdir(), 'bench_browser_'));
// The run config of a variant: the bench's own, with the loop the variant names.
function configOf(v) {
  const loop = v.split('@')[1];
  if (!loop) return { file: baseConfig, period: 20 };
  const m = /^(serial|parallel)(\d+)$/.exec(loop);
  if (!m) throw new Error(`--variants: '${v}': the loop is serialHZ or parallelHZ, e.g. h264@parallel200`);
  const cfg = JSON.parse(fs.readFileSync(baseConfig, 'utf8'));
  cfg.parallel_buses = m[1] === 'parallel';
  cfg.period_ms = 1000 / Number(m[2]);
  const file = path.join(scratch, `${loop}.json`);
  fs.writeFileSync(file, JSON.stringify(cfg));
  return { file, period: cfg.period_ms };
}

function host(variant) {
  const codec = codecOf(variant);
  const child = spawn(exe, ['teleop', '--browser', '--config', configOf(variant).file, '--codec', codec,
    '--token', 'bench-token-0123456789abcdef', '--cert-dir', path.join(root, 'out/bench/teleop_browser/cert'),
    '--json'], { cwd: root, stdio: ['ignore', 'pipe', 'pipe'] });
  let out = '', err = '';
  child.stdout.on('data', (d) => { out += d; });
  const url = new Promise((resolve, reject) => {
    child.stderr.on('data', (d) => {
      err += d;
      const m = /(https:\/\/localhost:\d+\/\?token=\S+)/.exec(err);
      if (m) resolve(m[1]);
    });
    child.on('exit', (code) => reject(new Error(`avaloha exited ${code}: ${err}`)));
  });
  const report = new Promise((resolve) => child.on('exit', (code, signal) => {
    const at = out.indexOf('{');
    try { resolve(JSON.parse(out.slice(at))); } catch { resolve({ error: `exit ${code} ${signal}: ${err.slice(-2000)}` }); }
  }));
  return { url, report, child, err: () => err };
}

async function round(codec) {
  const browser = await launch();
  const h = host(codec);
  try {
    return await measure(browser, h, codec);
  } finally {
    await browser.close();
    // A round that failed leaves no host behind to eat the next round's CPU.
    if (h.child.exitCode === null) h.child.kill('SIGKILL');
  }
}

async function measure(browser, h, codec) {
  const url = await h.url;
  h.child.on('exit', (code, signal) => {
    if (code || signal) console.error(`avaloha (${codec}) exited ${code} ${signal}: ${h.err().slice(-600)}`);
  });
  const page = await browser.newPage({ viewport: { width: 1300, height: 700 } });
  await page.goto(`${url}&codec=${codecOf(codec)}${jitterOf(codec) ? '&jitter=default' : ''}`);
  await page.waitForFunction(() => avaloha.framesDecoded > 10, null, { timeout: 60000 });
  // Level the head with the camera (drag), then start: the loop drives the AV arm from here.
  const box = await page.locator('#view').boundingBox();
  const cx = box.x + box.width / 2, cy = box.y + box.height / 2;
  // The status's head error while waiting is the tilt between head and camera: drag toward less.
  const teleop = () => page.evaluate(() => avaloha.status?.teleop);
  const nextTick = async () => {
    const t = (await teleop())?.tick ?? 0;
    await page.waitForFunction((t0) => (avaloha.status?.teleop?.tick ?? 0) > t0 + 5, t, { timeout: 10000 });
  };
  let step = 6;
  for (let i = 0; i < 120; ++i) {
    const before = await teleop();
    if (before?.start_ready) break;
    await page.mouse.move(cx, cy);
    await page.mouse.down();
    await page.mouse.move(cx, cy + step);  // 6 px = 0.024 rad of pitch
    await page.mouse.up();
    await nextTick();
    const after = await teleop();
    if (after && before && after.head_error_rad > before.head_error_rad) step = -step;
  }
  await page.click('#start');
  await page.waitForFunction(() => avaloha.status?.teleop?.phase === 'recording', null, { timeout: 10000 });
  // Keep the head moving a little so every pose changes the target.
  const wobble = setInterval(() => {
    page.mouse.move(cx, cy).then(() => page.mouse.down()).then(() => page.mouse.move(cx + 4, cy))
      .then(() => page.mouse.up()).catch(() => {});
  }, 500);
  await page.waitForTimeout(seconds * 1000);  // the measuring window
  clearInterval(wobble);
  const seen = await page.evaluate(() => ({ decoded: avaloha.framesDecoded, drawn: avaloha.framesDrawn, bad: avaloha.badCodes, video: avaloha.video, codec: avaloha.codec }));
  await page.close();
  const r = await h.report;
  if (r.error) return { error: r.error };
  const b = r.browser || {};
  const st = (r.stages || {}).input_to_write || {};
  return {
    codec, seen,
    decoded: b.video?.capture_to_decoded_ms, drawn: b.video?.capture_to_drawn_ms,
    sent_received: b.pose?.sent_to_received_ms, sent_bus: b.pose?.sent_to_bus_ms,
    received_bus_p50: (st.p50_us ?? 0) / 1000, received_bus_p99: (st.p99_us ?? 0) / 1000,
    frames_sent: b.video?.frames_sent, rtt: b.clock?.best_rtt_ms, clock: b.clock?.source,
    encode: b.video?.encode_ms,
  };
}

const median = (v) => { const s = [...v].sort((a, b) => a - b); return s[Math.floor(s.length / 2)]; };
const f = (x) => (x === undefined ? '-' : x.toFixed(1));

const launch = () => chromium.launch({
  executablePath: path.join(root, 'tests/browser/chromium'), headless: true,  // nice 5, see the script
  args: ['--no-sandbox', '--disable-gpu', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
    '--ignore-certificate-errors', '--disable-quic', '--no-first-run', '--disable-background-networking',
    '--disable-component-update', '--disable-sync', '--autoplay-policy=no-user-gesture-required',
    '--disable-features=WebRtcHideLocalIpsWithMdns'],
});
const results = [];
for (let i = 0; i < rounds; ++i) {
  for (const c of codecs) {
    let r;
    for (let attempt = 0; attempt < 2 && !r; ++attempt) {
      // A round whose start fails on a starved machine (a servo that timed out at configure)
      // is run once more; both failures are said.
      try {
        r = await round(c);
      } catch (e) {
        console.error(`round ${i + 1} ${c} failed: ${e.message.split('\n')[0]}`);
      }
    }
    if (!r) continue;
    if (r.error) { console.error(`round ${i + 1} ${c}: ${r.error}`); continue; }
    results.push(r);
    console.error(`round ${i + 1} ${c}: frames ${r.seen.decoded}, capture->decoded p50 ${f(r.decoded?.p50)} p99 ${f(r.decoded?.p99)} ms, ` +
      `->drawn p50 ${f(r.drawn?.p50)}, encode p50 ${f(r.encode?.p50)}, pose sent->received p50 ${f(r.sent_received?.p50)}, sent->bus p50 ${f(r.sent_bus?.p50)} p99 ${f(r.sent_bus?.p99)} ms, clock ${r.clock} (rtt ${f(r.rtt)})`);
  }
}
const summary = {};
for (const c of codecs) {
  const rs = results.filter((r) => r.codec === c);
  const stat = (get) => {
    const v = rs.map(get).filter((x) => x !== undefined);
    return { median: median(v), min: Math.min(...v), max: Math.max(...v) };
  };
  summary[c] = {
    rounds: rs.length,
    capture_to_decoded_p50: stat((r) => r.decoded?.p50), capture_to_decoded_p99: stat((r) => r.decoded?.p99),
    capture_to_drawn_p50: stat((r) => r.drawn?.p50), capture_to_drawn_p99: stat((r) => r.drawn?.p99),
    encode_p50: stat((r) => r.encode?.p50),
    pose_sent_to_received_p50: stat((r) => r.sent_received?.p50),
    pose_sent_to_bus_p50: stat((r) => r.sent_bus?.p50), pose_sent_to_bus_p99: stat((r) => r.sent_bus?.p99),
    pose_received_to_bus_p50: stat((r) => r.received_bus_p50),
    pose_received_to_bus_p99: stat((r) => r.received_bus_p99),
  };
}
if (args.includes('--json')) {
  console.log(JSON.stringify({ rounds, seconds, results, summary }, null, 1));
} else {
  console.log(`\nheadset path on loopback, 2 x 1280x720 at 30 fps, ${rounds} rounds x ${seconds} s per codec, interleaved`);
  console.log('codec | stage | median of rounds [min..max] | reference | ratio');
  for (const c of codecs) {
    const s = summary[c];
    const period = configOf(c).period;
    const row = (name, st, ref) => console.log(`${c} | ${name} | ${f(st.median)} [${f(st.min)}..${f(st.max)}] ms | ${ref} ms | ${(st.median / ref).toFixed(2)}`);
    row('capture -> decoded p50', s.capture_to_decoded_p50, 50);
    row('capture -> decoded p99', s.capture_to_decoded_p99, 50);
    row('capture -> drawn p50', s.capture_to_drawn_p50, 50);
    row('of it: in the encoder p50', s.encode_p50, 50);
    row('pose sent -> bus write p50', s.pose_sent_to_bus_p50, period);
    row('pose sent -> bus write p99', s.pose_sent_to_bus_p99, period);
    row('pose sent -> received p50', s.pose_sent_to_received_p50, period);
    row('pose received -> bus write p50 (loop)', s.pose_received_to_bus_p50, 2);
    row('pose received -> bus write p99 (loop)', s.pose_received_to_bus_p99, 5);
  }
}
