// Drives Debian's chromium (headless, software GL) against the headset page that
// `avaloha teleop --browser` serves, with Meta's IWER emulating a Quest 3 (head, two Touch
// controllers). Every wait is on an event of the page or the host (a status, a frame count),
// bounded so a failure fails instead of hanging. Prints one JSON object of what it saw.
//
//   node headset.mjs refusals URL                  token and Origin checks (no browser)
//   node headset.mjs race URL                      two upgrades at one instant, 20 times
//   node headset.mjs xr URL [--screenshot F]       the whole operator's session, in XR
//   node headset.mjs shared URL [--screenshot F]   a grip takes the right arm from the driver:
//                                                  who commands, on the page and the headset
//   node headset.mjs desktop URL [--jpeg] [--codec C] [--seconds S] [--screenshot F]
import https from 'node:https';
import tls from 'node:tls';
import { readFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import { chromium } from 'playwright-core';

const require = createRequire(import.meta.url);
const [mode, url, ...rest] = process.argv.slice(2);
const opt = (name, fallback) => {
  const i = rest.indexOf(name);
  return i < 0 ? fallback : rest[i + 1];
};
const flag = (name) => rest.includes(name);
const result = { mode, checks: {}, notes: [] };
const check = (name, ok, detail) => { result.checks[name] = { ok: Boolean(ok), detail }; };
const done = (code = 0) => { console.log(JSON.stringify(result)); process.exit(code); };

// ---- refusals: plain HTTPS, no browser ----
function request(target, headers = {}) {
  return new Promise((resolve) => {
    const u = new URL(target);
    const req = https.request({ host: u.hostname, port: u.port, path: u.pathname + u.search, headers,
      rejectUnauthorized: false, agent: false }, (res) => {
      let body = '';
      res.on('data', (d) => { body += d; });
      res.on('end', () => resolve({ status: res.statusCode, body }));
    });
    req.on('upgrade', (res, socket) => { socket.destroy(); resolve({ status: 101, body: '' }); });
    req.on('error', (e) => resolve({ status: -1, body: String(e) }));
    req.end();
  });
}

async function refusals() {
  const u = new URL(url);
  const token = u.searchParams.get('token');
  const base = `${u.protocol}//${u.host}`;
  const ws = (t, origin) => request(`${base}/ws?token=${t}`, {
    Connection: 'Upgrade', Upgrade: 'websocket', 'Sec-WebSocket-Version': '13',
    'Sec-WebSocket-Key': 'dGhlIHNhbXBsZSBub25jZQ==', Origin: origin, Host: u.host });
  const page = await request(url);
  check('page_with_token', page.status === 200 && page.body.includes('teleop.js?token='), page.status);
  const none = await request(`${base}/`);
  check('page_without_token_refused', none.status === 403 && /session token/.test(none.body), none.status);
  const wrong = await request(`${base}/?token=${token.replace(/.$/, (c) => (c === '0' ? '1' : '0'))}`);
  check('page_with_wrong_token_refused', wrong.status === 403, wrong.status);
  const script = await request(`${base}/teleop.js`);
  check('script_without_token_refused', script.status === 403, script.status);
  const evil = await ws(token, 'https://evil.example');
  check('socket_from_other_origin_refused', evil.status === 403, evil.status);
  const noOrigin = await ws(token, '');
  check('socket_without_origin_refused', noOrigin.status === 403, noOrigin.status);
  const rebound = await request(`${base}/ws?token=${token}`, { Connection: 'Upgrade', Upgrade: 'websocket',
    'Sec-WebSocket-Version': '13', 'Sec-WebSocket-Key': 'dGhlIHNhbXBsZSBub25jZQ==',
    Origin: `https://attacker.example:${u.port}`, Host: `attacker.example:${u.port}` });
  check('socket_from_rebound_host_refused', rebound.status === 403, rebound.status);
  const noToken = await ws('', `${base}`);
  check('socket_without_token_refused', noToken.status === 403, noToken.status);
  const ok = await ws(token, base);
  check('socket_same_origin_accepted', ok.status === 101, ok.status);
  // An accepted socket that never says hello is not a page: held open through a dozen of the
  // host's statuses (over a second of them), it must leave nothing in the episode's telemetry.
  const held = await new Promise((resolve) => {
    const req = https.request({ host: u.hostname, port: u.port, path: `/ws?token=${token}`, agent: false,
      rejectUnauthorized: false, headers: { Connection: 'Upgrade', Upgrade: 'websocket',
        'Sec-WebSocket-Version': '13', 'Sec-WebSocket-Key': 'dGhlIHNhbXBsZSBub25jZQ==', Origin: base, Host: u.host } });
    req.on('upgrade', (res, socket) => {
      let text = '', statuses = 0;
      const timer = setTimeout(() => { socket.destroy(); resolve(statuses); }, 30000);
      socket.on('data', (d) => {
        text += d.toString('latin1');  // the host's frames are unmasked: its JSON reads as is
        statuses = text.split('"type":"status"').length - 1;
        if (statuses >= 12) { clearTimeout(timer); socket.destroy(); resolve(statuses); }
      });
    });
    req.on('error', () => resolve(-1));
    req.end();
  });
  check('silent_socket_held_through_statuses', held >= 12, held);
  done(Object.values(result.checks).every((c) => c.ok) ? 0 : 1);
}

// ---- race: two upgrades written at one instant, twenty times; one page at a time ----
async function race() {
  const u = new URL(url);
  const token = u.searchParams.get('token');
  const upgrade = `GET /ws?token=${token} HTTP/1.1\r\nHost: ${u.host}\r\nOrigin: ${u.origin}\r\n` +
    'Connection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\n' +
    'Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n';
  const open = () => new Promise((resolve) => {
    const s = tls.connect({ host: u.hostname, port: Number(u.port), rejectUnauthorized: false },
      () => resolve(s));
    s.on('error', () => resolve(null));
  });
  // The status code of the reply's first line, or -1 when the socket ends without one.
  const status = (s) => new Promise((resolve) => {
    let text = '';
    const timer = setTimeout(() => resolve(-1), 30000);
    s.on('data', (d) => {
      text += d.toString('latin1');
      const m = /^HTTP\/1\.1 (\d{3})/.exec(text);
      if (m) { clearTimeout(timer); resolve(Number(m[1])); }
    });
    s.on('close', () => { clearTimeout(timer); resolve(-1); });
  });
  let single = 0, double = 0, tries = 0;
  const seen = [];
  while (single < 20 && tries < 200) {
    ++tries;
    const [a, b] = await Promise.all([open(), open()]);
    if (!a || !b) { seen.push('no connection'); break; }
    const replies = [status(a), status(b)];
    a.write(upgrade);  // back to back, in one turn of node's loop
    b.write(upgrade);
    const codes = await Promise.all(replies);
    a.destroy();
    b.destroy();
    const ok = codes.filter((c) => c === 101).length;
    if (ok === 2) ++double;
    if (ok === 1 && codes.includes(409)) ++single;
    // Both 409: the last trial's page is still being closed on the host; try again.
    if (seen.length < 40) seen.push(codes.join('/'));
  }
  check('never_two_pages', double === 0, `${double} of ${tries} trials gave two 101s`);
  check('one_page_and_one_refusal', single === 20, `${single} of ${tries}: ${seen.join(' ')}`);
  done(Object.values(result.checks).every((c) => c.ok) ? 0 : 1);
}

// ---- the browser ----
async function launch(extra = []) {
  return chromium.launch({
    // The wrapper: nice 5, no CAP_SYS_NICE (see the script).
    executablePath: new URL('./chromium', import.meta.url).pathname,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
      '--ignore-certificate-errors', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--autoplay-policy=no-user-gesture-required',
      // Host candidates as addresses, not mDNS names: the host's libnice resolves no .local names.
      '--disable-features=WebRtcHideLocalIpsWithMdns', ...extra],
  });
}

const state = (page) => page.evaluate(() => ({
  connected: avaloha.connected, video: avaloha.video, why: avaloha.videoWhy, codec: avaloha.codec,
  decoded: avaloha.framesDecoded, drawn: avaloha.framesDrawn, firstId: avaloha.firstId, lastId: avaloha.lastId,
  backwards: avaloha.idsBackwards, badCodes: avaloha.badCodes, poses: avaloha.posesSent,
  onChannel: avaloha.posesOnChannel, xr: avaloha.xr, xrFrames: avaloha.xrFrames, errors: avaloha.errors,
  status: avaloha.status,
}));
const waitFor = (page, fn, arg, ms, what) => page.waitForFunction(fn, arg, { timeout: ms, polling: 'raf' })
  .then(() => true, () => { result.notes.push(`timed out waiting for ${what}`); return false; });

async function videoChecks(page, expect, minFrames) {
  // Frames decoded, and two ids read from them (WebRTC frames are read one in 15).
  const ok = await waitFor(page, (n) => avaloha.framesDecoded >= n && avaloha.lastId > avaloha.firstId,
    minFrames, 60000, `${minFrames} frames`);
  const s = await state(page);
  check('video_path', s.video === expect, `${s.video} ${s.codec} ${s.why}`);
  check('frames_decoded', ok && s.decoded >= minFrames, s.decoded);
  check('frame_ids_increasing', s.backwards === 0 && s.lastId > s.firstId, `${s.firstId}..${s.lastId}, ${s.backwards} backwards, ${s.badCodes} unreadable`);
  return s;
}

async function desktop() {
  const browser = await launch(flag('--no-webgl') ? ['--disable-webgl', '--disable-3d-apis'] : []);
  const page = await browser.newPage({ viewport: { width: 1300, height: 800 } });
  let pageErrors = 0;
  page.on('pageerror', (e) => { ++pageErrors; result.notes.push(`pageerror: ${e.message}`); });
  const q = (flag('--jpeg') ? '&video=jpeg' : '') + (opt('--codec') ? `&codec=${opt('--codec')}` : '');
  await page.goto(url + q);
  const s = await videoChecks(page, flag('--jpeg') ? 'jpeg' : 'webrtc', Number(opt('--frames', 20)));
  if (flag('--jpeg')) {
    const shown = await page.textContent('#video-mode');
    check('fallback_said_on_screen', /JPEG over the WebSocket/.test(shown), shown);
  }
  // Waiting for the start with the head 30 degrees off the camera: the status says which way
  // to drag and how far (issue 29 item 6: "level your head with the camera" said neither).
  const hint = await waitFor(page, () => /drag the view (up|down) about \d+ px to level it with the camera/
    .test(document.getElementById('flags').textContent), null, 20000, 'the levelling hint');
  check('level_hint_says_how', hint, await page.textContent('#flags'));
  if (flag('--no-webgl')) {  // a browser with WebGL off: drawn flat, and said
    const shown = await page.textContent('#video-mode');
    check('flat_view_said', /no WebGL 2 in this browser: the view is drawn flat/.test(shown), shown);
    check('frames_drawn_flat', s.drawn > 0, s.drawn);
  }
  if (opt('--codec') === 'vp8') {  // a page that offers no H.264, as Firefox without OpenH264
    const shown = await page.textContent('#video-mode');
    check('vp8_said_with_why', /WebRTC VP8 \(this browser decodes no H\.264 for WebRTC\)/.test(shown), shown);
  }
  // The mouse turns the head: the host takes the poses (its status counts them).
  const box = await page.locator('#view').boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width / 2 + 120, box.y + box.height / 2, { steps: 12 });
  await page.mouse.up();
  const accepted = await waitFor(page, (n) => avaloha.status && avaloha.status.teleop &&
    avaloha.status.teleop.accepted > n, s.status && s.status.teleop ? s.status.teleop.accepted + 30 : 30, 30000, 'poses taken');
  check('desktop_poses_taken', accepted, (await state(page)).status?.teleop?.accepted);
  const seconds = Number(opt('--seconds', 0));
  if (seconds > 0) await page.waitForTimeout(seconds * 1000);  // a benchmark's measuring time
  if (opt('--screenshot')) await page.screenshot({ path: opt('--screenshot') });
  check('no_page_errors', pageErrors === 0, pageErrors);
  result.final = await state(page);
  await browser.close();
  done(Object.values(result.checks).every((c) => c.ok) ? 0 : 1);
}

// ---- the operator's session in XR ----
const iwer = readFileSync(require.resolve('iwer/build/iwer.min.js'), 'utf8');

// The page on an emulated Quest 3, in XR.
async function openXr(browser) {
  const context = await browser.newContext({ viewport: { width: 1300, height: 800 } });
  await context.addInitScript({ content: `${iwer}
    window.__device = new IWER.XRDevice(IWER.metaQuest3);
    window.__device.installRuntime({ forceInstall: true });
    window.__device.position.set(0, 1.6, 0);` });
  const page = await context.newPage();
  page.on('pageerror', (e) => result.notes.push(`pageerror: ${e.message}`));
  await page.goto(url);
  await waitFor(page, () => !document.getElementById('enter-xr').disabled, null, 20000, 'Enter VR enabled');
  await page.click('#enter-xr');
  const inXr = await waitFor(page, () => avaloha.xr && avaloha.xrFrames > 10, null, 20000, 'XR frames');
  check('entered_xr', inXr, (await state(page)).xrFrames);
  return page;
}

async function xr() {
  const browser = await launch();
  const page = await openXr(browser);
  await videoChecks(page, 'webrtc', 20);

  // Head, controllers and buttons are set on the emulated Quest; the page reads them every XR
  // frame. Pitch the head down until the host says it is level with the camera.
  const setHead = (pitch, yaw) => page.evaluate(([p, y]) => {
    const cy = Math.cos(y / 2), sy = Math.sin(y / 2), cp = Math.cos(p / 2), sp = Math.sin(p / 2);
    __device.quaternion.set(cy * sp, sy * cp, -sy * sp, cy * cp);
  }, [pitch, yaw]);
  const teleop = () => page.evaluate(() => avaloha.status && avaloha.status.teleop);
  // Wait for a status the host published after now (the page has sent the new pose).
  // Named predicates: the page's CSP forbids eval, so none can be built from text in the page.
  const nextStatus = async (pred, ms, what) => {
    const s0 = (await teleop()) || { tick: 0, episode: 0 };
    return waitFor(page, ([t, e, p]) => {
      const s = avaloha.status && avaloha.status.teleop;
      if (!s || (s.episode === e && s.tick <= t + 2)) return false;
      switch (p) {
        case 'recording': return s.phase === 'recording';
        case 'followed': return !s.head_out_of_sync && s.head_error_rad < 0.1;
        case 'right engaged': return s.hands_engaged[1];
        case 'right released': return !s.hands_engaged[1];
        default: return true;
      }
    }, [s0.tick, s0.episode, pred], ms, what);
  };
  let pitch = 0;
  let ready = false;
  for (; pitch > -1.2 && !ready; pitch -= 0.05) {
    await setHead(pitch, 0);
    const t0 = (await teleop())?.tick ?? 0;
    await waitFor(page, (t) => avaloha.status?.teleop?.tick > t + 2, t0, 20000, 'a status');
    ready = (await teleop()).start_ready;
  }
  pitch += 0.05;
  check('start_ready_when_level', ready, pitch.toFixed(2));
  // The right controller in front of the body, its grip held (the clutch), then A.
  await page.evaluate(() => {
    const r = __device.controllers.right, l = __device.controllers.left;
    r.position.set(0.2, 1.2, -0.4);
    l.position.set(-0.2, 1.2, -0.4);
    r.updateButtonValue('squeeze', 1);
    r.updateButtonValue('a-button', 1);
  });
  const recording = await nextStatus('recording', 20000, 'recording');
  check('start_button_starts_recording', recording, (await teleop())?.phase);
  await page.evaluate(() => __device.controllers.right.updateButtonValue('a-button', 0));

  // A scripted head path: turn left 0.4 rad over 2 s, as the XR frames come (the operator's
  // time is the page's clock); the AV arm follows through the loop's IK.
  const turn = (from, to, ms, p) => page.evaluate(([a, b, d, pp]) => new Promise((resolve) => {
    const t0 = performance.now();
    const step = () => {
      const k = Math.min(1, (performance.now() - t0) / d);
      const y = a + (b - a) * k;
      const cy = Math.cos(y / 2), sy = Math.sin(y / 2), cp = Math.cos(pp / 2), sp = Math.sin(pp / 2);
      __device.quaternion.set(cy * sp, sy * cp, -sy * sp, cy * cp);
      if (k < 1) requestAnimationFrame(step); else resolve();
    };
    step();
  }), [from, to, ms, p]);
  await turn(0, 0.4, 2000, pitch);
  const followed = await nextStatus('followed', 30000, 'the camera to follow');
  check('head_path_followed', followed, JSON.stringify({ m: (await teleop())?.head_error_m, rad: (await teleop())?.head_error_rad }));

  // The right hand: engaged (grip held) it moves 6 cm; released it holds while the controller
  // moves 12 cm further.
  const moveHand = (dz, ms) => page.evaluate(([d, t]) => new Promise((resolve) => {
    const r = __device.controllers.right;
    const z0 = r.position.z, t0 = performance.now();
    const step = () => {
      const k = Math.min(1, (performance.now() - t0) / t);
      r.position.set(0.2, 1.2, z0 + d * k);
      if (k < 1) requestAnimationFrame(step); else resolve();
    };
    step();
  }), [dz, ms]);
  await moveHand(-0.06, 1000);
  await nextStatus('right engaged', 10000, 'the right hand engaged');
  await page.evaluate(() => __device.controllers.right.updateButtonValue('squeeze', 0));
  const released = await nextStatus('right released', 10000, 'the right hand released');
  check('released_grip_disengages', released, (await teleop())?.hands_engaged);
  await moveHand(-0.12, 1000);
  await nextStatus('any', 10000, 'a status after the released move');

  if (opt('--screenshot')) await page.screenshot({ path: opt('--screenshot') });
  // B saves the episode; the next one waits for its start.
  await page.evaluate(() => __device.controllers.right.updateButtonValue('b-button', 1));
  const saved = await waitFor(page, () => avaloha.status?.teleop?.episode === 2, null, 30000, 'episode 2');
  check('stop_button_saves', saved, (await teleop())?.episode);
  await page.evaluate(() => __device.controllers.right.updateButtonValue('b-button', 0));

  // A second page while this one is connected is turned away.
  const second = await request(`${url.replace('/?', '/ws?')}`, { Connection: 'Upgrade', Upgrade: 'websocket',
    'Sec-WebSocket-Version': '13', 'Sec-WebSocket-Key': 'dGhlIHNhbXBsZSBub25jZQ==',
    Origin: new URL(url).origin, Host: new URL(url).host });
  check('second_page_refused', second.status === 409, second.status);

  // Episode 2 starts, then the page closes mid-episode: the host stops safe on its own.
  await page.evaluate(() => __device.controllers.right.updateButtonValue('a-button', 1));
  const second_rec = await nextStatus('recording', 20000, 'recording 2');
  check('second_episode_records', second_rec, (await teleop())?.phase);
  result.final = await state(page);
  await page.close();
  await browser.close();
  done(Object.values(result.checks).every((c) => c.ok) ? 0 : 1);
}

// ---- shared control in XR: who commands, on the page and on the headset's status panel ----
async function shared() {
  const browser = await launch();
  const page = await openXr(browser);
  // What the operator sees: the page's line and the panel drawn in the headset (its last lines).
  const shown = (who) => waitFor(page, (w) => {
    const t = avaloha.status && avaloha.status.teleop;
    const line = document.getElementById('commander').textContent;
    return Boolean(t && t.shared && t.shared.right === w && line.includes(`right ${w}`) &&
      avaloha.hud.includes(line));
  }, who, 20000, `right ${who} shown`);
  const seen = () => page.evaluate(() => ({ line: document.getElementById('commander').textContent,
    hud: avaloha.hud, shared: avaloha.status?.teleop?.shared }));
  check('policy_shown_at_first', await shown('policy'), await seen());
  // The right grip held, its trigger where the policy left the gripper: the arm is the operator's.
  await page.evaluate(() => {
    const r = __device.controllers.right, l = __device.controllers.left;
    r.position.set(0.2, 1.2, -0.4);
    l.position.set(-0.2, 1.2, -0.4);
    r.updateButtonValue('trigger', 0.5);
    r.updateButtonValue('squeeze', 1);
  });
  check('operator_shown_while_grip_held', await shown('operator'), await seen());
  await page.evaluate(() => __device.controllers.right.updateButtonValue('squeeze', 0));
  check('policy_shown_after_release', await shown('policy'), await seen());
  if (opt('--screenshot')) await page.screenshot({ path: opt('--screenshot') });
  result.final = await state(page);
  await page.close();
  await browser.close();
  done(Object.values(result.checks).every((c) => c.ok) ? 0 : 1);
}

const run = { refusals, race, desktop, xr, shared }[mode];
if (!run || !url) {
  console.error('usage: node headset.mjs refusals|race|desktop|xr|shared URL [options]');
  process.exit(2);
}
run().catch((e) => { result.notes.push(`error: ${e.stack || e}`); done(1); });
