// The AV-ALOHA headset page: served by `avaloha teleop --browser`, no library, nothing fetched
// from elsewhere. It shows the ZED Mini's two eyes (WebRTC, or JPEG over the WebSocket where
// WebRTC cannot connect) to each eye in immersive VR, or side by side on a desktop, and sends the
// viewer pose, both controllers, triggers, grips and buttons every XR (or window) frame.
// Poses are WebXR's: right-handed, metres, +x right, +y up, -z forward, quaternions (x, y, z, w).

const params = new URLSearchParams(location.search);
const token = params.get('token') || '';
const wantJpeg = params.get('video') === 'jpeg';  // force the fallback (tests, odd networks)
const onlyCodec = params.get('codec');             // h264 | vp8: offer the host only this one
const defaultJitter = params.get('jitter') === 'default';  // keep the browser's jitter buffer
const $ = (id) => document.getElementById(id);

// What a test (or a curious operator in the console) can read.
const state = {
  connected: false, welcome: null, video: 'none', videoWhy: '', codec: '',
  framesDecoded: 0, firstId: -1, lastId: -1, idsBackwards: 0, badCodes: 0,
  framesDrawn: 0, posesSent: 0, posesOnChannel: 0, xr: false, xrFrames: 0,
  status: null, errors: [], closedByHost: '',
  hud: [],  // the lines the headset's status panel shows, as last drawn
};
window.avaloha = state;

// ---- the socket ------------------------------------------------------------------------------
let ws = null;
let pc = null, channel = null, fallbackTimer = 0;
const timings = [], rtpTimings = [];  // [id or RTP timestamp, decoded_ms, drawn_ms]
const anchors = [];  // [RTP timestamp, id read from the image]: ties RTP time to capture ticks

function send(obj) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj));
}

function codecs() {
  if (wantJpeg || !window.RTCPeerConnection || !window.RTCRtpReceiver) return [];
  const have = (RTCRtpReceiver.getCapabilities('video') || { codecs: [] }).codecs
    .map((c) => c.mimeType.toLowerCase());
  const out = [];
  if (have.includes('video/h264')) out.push('h264');
  if (have.includes('video/vp8')) out.push('vp8');
  return onlyCodec ? out.filter((c) => c === onlyCodec) : out;
}

function hello() {
  closePeer();
  send({ type: 'hello', codecs: codecs(), mode: state.xr ? 'xr' : 'desktop' });
}

function connect() {
  ws = new WebSocket(`wss://${location.host}/ws?token=${encodeURIComponent(token)}`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => { state.connected = true; showConnection(); hello(); };
  ws.onclose = (e) => {
    state.connected = false;
    state.closedByHost = e.reason || String(e.code);
    closePeer();
    showConnection();
  };
  ws.onerror = () => state.errors.push('websocket error');
  ws.onmessage = (e) => {
    if (typeof e.data !== 'string') { onJpeg(e.data); return; }
    let m;
    try { m = JSON.parse(e.data); } catch { return; }
    switch (m.type) {
      case 'welcome': onWelcome(m); break;
      case 'offer': onOffer(m.sdp); break;
      case 'ice': if (pc) pc.addIceCandidate({ candidate: m.candidate, sdpMLineIndex: m.mline }).catch(() => {}); break;
      case 'ping': {
        const t = performance.now();
        send({ type: 'pong', ping: m.ping, t, epoch: performance.timeOrigin + t });
        break;
      }
      case 'status': onStatus(m); break;
      case 'reset': hello(); break;
    }
  };
}

function showConnection() {
  const c = $('connection');
  c.textContent = state.connected ? 'connected' : `not connected (${state.closedByHost || 'no answer'})`;
  c.className = state.connected ? 'good' : 'bad';
}

// ---- video -----------------------------------------------------------------------------------
const video = $('video');
let jpegFrame = null;  // {bitmap, id, decoded}
let rvfcSeen = false;

function onWelcome(m) {
  state.welcome = m;
  state.video = m.video;
  state.videoWhy = m.why;
  state.codec = m.codec;
  showVideoMode();
  if (m.video !== 'webrtc') return;
  pc = new RTCPeerConnection({ iceServers: [] });  // LAN only: no STUN, no TURN
  pc.ontrack = (e) => {
    // Show each frame as soon as it is decoded: no jitter buffer beyond what decoding needs
    // (jitterBufferTarget is the standard name, playoutDelayHint Chrome's older one).
    if (!defaultJitter) {
      try { e.receiver.jitterBufferTarget = 0; } catch { /* not in this browser */ }
      try { e.receiver.playoutDelayHint = 0; } catch { /* not in this browser */ }
    }
    video.srcObject = e.streams[0] || new MediaStream([e.track]);
    video.play().catch(() => {});
  };
  pc.ondatachannel = (e) => { channel = e.channel; };
  pc.onicecandidate = (e) => {
    if (e.candidate) send({ type: 'ice', candidate: e.candidate.candidate, mline: e.candidate.sdpMLineIndex || 0 });
  };
  pc.onconnectionstatechange = () => {
    if (pc && pc.connectionState === 'failed') fallBack('the WebRTC connection failed');
  };
  // No video within 8 s: JPEG over the socket, said on screen.
  fallbackTimer = setTimeout(() => { if (state.framesDecoded === 0) fallBack('WebRTC did not connect in 8 s'); }, 8000);
}

async function onOffer(sdp) {
  if (!pc) return;
  try {
    await pc.setRemoteDescription({ type: 'offer', sdp });
    const answer = await pc.createAnswer();
    await pc.setLocalDescription(answer);
    send({ type: 'answer', sdp: answer.sdp });
  } catch (e) {
    state.errors.push(`answer: ${e}`);
    fallBack(`the browser refused the offer (${e.name || e})`);
  }
}

function fallBack(why) {
  closePeer();
  state.video = 'jpeg';
  state.videoWhy = why;
  showVideoMode();
  send({ type: 'video', mode: 'jpeg' });
}

function closePeer() {
  clearTimeout(fallbackTimer);
  if (pc) pc.close();
  pc = null;
  channel = null;
}

function showVideoMode() {
  const v = $('video-mode');
  const text = state.video === 'webrtc'
    ? `video: WebRTC ${state.codec.toUpperCase()}${state.videoWhy ? ` (${state.videoWhy})` : ''}`
    : state.video === 'jpeg' ? `video: JPEG over the WebSocket (${state.videoWhy})`
      : `no video (${state.videoWhy})`;
  v.textContent = gl ? text : `${text} · no WebGL 2 in this browser: the view is drawn flat, and there is no headset mode`;
  v.className = state.video === 'webrtc' && gl ? 'good' : 'warn';
  statusDirty = true;
}

// The capture tick drawn into the frame: 2 rows of 16 cells, 24 bits + an 8-bit check.
const codeCanvas = document.createElement('canvas');
const codeCtx = codeCanvas.getContext('2d', { willReadFrequently: true });
function readCode(source, height) {
  const c = state.welcome ? state.welcome.cell : 4;
  codeCanvas.width = 16 * c;
  codeCanvas.height = 2 * c;
  codeCtx.drawImage(source, 0, height - 2 * c, 16 * c, 2 * c, 0, 0, 16 * c, 2 * c);
  const px = codeCtx.getImageData(0, 0, 16 * c, 2 * c).data;
  let word = 0;
  for (let bit = 0; bit < 32; ++bit) {
    const x = (bit % 16) * c + (c >> 1), y = Math.floor(bit / 16) * c + (c >> 1);
    const i = (y * 16 * c + x) * 4;
    const luma = 0.299 * px[i] + 0.587 * px[i + 1] + 0.114 * px[i + 2];
    if (luma > 128) word |= (1 << bit);
  }
  word >>>= 0;
  const v = word & 0xFFFFFF, check = (word >>> 24) & 0xFF;
  if ((((v ^ (v >>> 8) ^ (v >>> 16)) & 0xFF) ^ 0xA5) !== check) { state.badCodes++; return -1; }
  return v;
}

// The frame ids read from the images: increasing, or counted as going back.
function noteId(id) {
  if (id < 0 || id === state.lastId) return;
  if (id < state.lastId) state.idsBackwards++;
  if (state.firstId < 0) state.firstId = id;
  state.lastId = id;
}

// The newest decoded frame: its key (RTP timestamp, or the id drawn into it), when decoded.
let current = null;
function decodedFrame(key, rtp, decoded) {
  state.framesDecoded++;
  clearTimeout(fallbackTimer);
  current = { key, rtp, decoded };
}

function onVideoFrame(now, meta) {
  rvfcSeen = true;
  // Decoded: the last packet's arrival plus the decode time, where the browser says them;
  // otherwise when the frame was handed to the compositor.
  const decoded = (meta.receiveTime !== undefined && meta.processingDuration !== undefined)
    ? meta.receiveTime + meta.processingDuration * 1000 : meta.presentationTime;
  const height = meta.height || video.videoHeight;
  if (meta.rtpTimestamp !== undefined) {
    // The RTP timestamp names the frame (the host maps it to its capture); the id drawn into
    // the image is read on every 15th frame only: reading pixels back costs a GPU stall.
    decodedFrame(meta.rtpTimestamp >>> 0, true, decoded);
    if (state.framesDecoded % 15 === 1) {
      const id = readCode(video, height);
      noteId(id);
      if (id >= 0 && anchors.length < 16) anchors.push([meta.rtpTimestamp >>> 0, id]);
    }
  } else {
    const id = readCode(video, height);
    noteId(id);
    if (id >= 0) decodedFrame(id, false, decoded);
  }
  video.requestVideoFrameCallback(onVideoFrame);
}
if ('requestVideoFrameCallback' in HTMLVideoElement.prototype) video.requestVideoFrameCallback(onVideoFrame);

async function onJpeg(buffer) {
  if (state.video !== 'jpeg' || buffer.byteLength < 8) return;
  const head = new DataView(buffer);
  if (head.getUint32(0, false) !== 0x41564A31) return;  // "AVJ1"
  const id = head.getUint32(4, true);
  try {
    const bitmap = await createImageBitmap(new Blob([new Uint8Array(buffer, 8)], { type: 'image/jpeg' }));
    // Decodes run side by side and may finish out of order: never show an older frame after a
    // newer one (a new session's ticks start again from 0, hence the margin).
    if (jpegFrame && id <= jpegFrame.id && jpegFrame.id - id < 1000) {
      bitmap.close();
      return;
    }
    if (jpegFrame) jpegFrame.bitmap.close();
    jpegFrame = { bitmap, id, decoded: performance.now() };
    noteId(id);
    decodedFrame(id, false, jpegFrame.decoded);
  } catch (e) {
    state.errors.push(`jpeg: ${e}`);
  }
}

setInterval(() => {  // the page's timings, twice a second
  if (timings.length || rtpTimings.length)
    send({ type: 'timings', frames: timings.splice(0, 256), rtp: rtpTimings.splice(0, 256), anchors: anchors.splice(0, 16) });
}, 500);

// ---- drawing (WebGL2: one textured quad per eye, head-locked, and the status panel) ----------
const canvas = $('view');
const gl = canvas.getContext('webgl2', { xrCompatible: true, antialias: false });
// No WebGL 2 (switched off, a blocklisted GPU): the desktop view is drawn flat with the 2D
// canvas instead, and the page says so; the headset needs WebGL, so Enter VR stays off.
const flat = gl ? null : canvas.getContext('2d');
let program, quad, videoTex, statusTex;
const statusCanvas = document.createElement('canvas');
statusCanvas.width = 1024;
statusCanvas.height = 200;
let statusDirty = true;
let drawnKey = -1;

function setupGl() {
  const vs = `#version 300 es
    in vec2 corner; uniform mat4 projection; uniform vec4 rect; uniform vec4 uv; out vec2 tc;
    void main() {
      tc = vec2(mix(uv.x, uv.z, corner.x), mix(uv.w, uv.y, corner.y));
      gl_Position = projection * vec4(rect.x + corner.x * rect.z, rect.y + corner.y * rect.w, -1.0, 1.0);
    }`;
  const fs = `#version 300 es
    precision mediump float; in vec2 tc; uniform sampler2D image; out vec4 color;
    void main() { color = texture(image, tc); }`;
  const compile = (type, text) => {
    const s = gl.createShader(type);
    gl.shaderSource(s, text);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  };
  program = gl.createProgram();
  gl.attachShader(program, compile(gl.VERTEX_SHADER, vs));
  gl.attachShader(program, compile(gl.FRAGMENT_SHADER, fs));
  gl.linkProgram(program);
  quad = gl.createBuffer();
  gl.bindBuffer(gl.ARRAY_BUFFER, quad);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([0, 0, 1, 0, 0, 1, 1, 1]), gl.STATIC_DRAW);
  const texture = () => {
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, 1, 1, 0, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array([0, 0, 0, 255]));
    return t;
  };
  videoTex = texture();
  statusTex = texture();
}

// The newest frame into the eye texture, once per new frame; its timing once it is drawn.
function uploadEyes(now) {
  let source = null;
  if (state.video === 'jpeg' && jpegFrame) {
    source = jpegFrame.bitmap;
  } else if (state.video === 'webrtc' && video.readyState >= 2) {
    source = video;
    if (!rvfcSeen) {  // immersive sessions where the frame callback does not fire: read it here
      const id = readCode(video, video.videoHeight);
      noteId(id);
      if (id >= 0 && (!current || current.key !== id)) decodedFrame(id, false, now);
    }
  }
  if (!source || !current || current.key === drawnKey) return;
  if (gl) {
    gl.bindTexture(gl.TEXTURE_2D, videoTex);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, source);
  } else if (flat) {
    const w = state.welcome, sw = source.videoWidth || source.width, sh = source.videoHeight || source.height;
    const code = w ? 2 * w.cell : 0;  // the frame-id rows, left out as in drawEye
    flat.drawImage(source, 0, 0, sw, Math.max(1, sh - code), 0, 0, canvas.width, canvas.height);
  }
  drawnKey = current.key;
  state.framesDrawn++;
  const list = current.rtp ? rtpTimings : timings;
  list.push([current.key, current.decoded, now]);
  if (list.length > 1024) list.splice(0, list.length - 1024);
}

function drawStatusTexture() {
  if (!gl || !statusDirty) return;
  statusDirty = false;
  const c = statusCanvas.getContext('2d');
  c.fillStyle = 'rgba(0,0,0,0.75)';
  c.fillRect(0, 0, statusCanvas.width, statusCanvas.height);
  // Who commands has a line of its own: the flags are cut to fit, and this must never be.
  const lines = [
    [$('phase').textContent, '36px sans-serif', '#fff'],
    [$('commander').textContent, '30px sans-serif', $('commander').className === 'warn' ? '#fc4' : '#8f8'],
    [$('flags').textContent.slice(0, 70), '28px sans-serif', '#fc4'],
    [$('video-mode').textContent.slice(0, 70), '28px sans-serif', '#aaa'],
  ].filter(([text]) => text);
  lines.forEach(([text, font, colour], i) => {
    c.font = font;
    c.fillStyle = colour;
    c.fillText(text, 20, 45 + 46 * i);
  });
  state.hud = lines.map(([text]) => text);
  gl.bindTexture(gl.TEXTURE_2D, statusTex);
  gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, statusCanvas);
}

function drawQuad(texture, projection, rect, uv) {
  gl.useProgram(program);
  gl.bindBuffer(gl.ARRAY_BUFFER, quad);
  const loc = gl.getAttribLocation(program, 'corner');
  gl.enableVertexAttribArray(loc);
  gl.vertexAttribPointer(loc, 2, gl.FLOAT, false, 0, 0);
  gl.uniformMatrix4fv(gl.getUniformLocation(program, 'projection'), false, projection);
  gl.uniform4fv(gl.getUniformLocation(program, 'rect'), rect);
  gl.uniform4fv(gl.getUniformLocation(program, 'uv'), uv);
  gl.activeTexture(gl.TEXTURE0);
  gl.bindTexture(gl.TEXTURE_2D, texture);
  gl.uniform1i(gl.getUniformLocation(program, 'image'), 0);
  gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
}

// One eye: its half of the side-by-side frame on a quad 1 m ahead that spans the ZED's field of
// view (so the scene keeps its angular size), and the status panel below it.
// One eye's picture at its angular size. The frame-id code (the bottom 2 cells of rows) is
// for the latency figures, not the operator: those rows are left out, in both eyes alike. The
// status panel is drawn in the headset only (the desktop page has it above the view).
function drawEye(projection, eye, withStatus) {
  const w = state.welcome;
  const fovy = ((w && w.fovy_deg) || 66.21) * Math.PI / 180;
  const hh = Math.tan(fovy / 2), hw = hh * (w ? w.eye_width / w.eye_height : 4 / 3);
  const crop = w && w.eye_height > 0 ? Math.min(0.2, (2 * w.cell) / w.eye_height) : 0;
  const uv = eye === 'right' ? [0.5, 0, 1, 1 - crop] : [0, 0, 0.5, 1 - crop];
  drawQuad(videoTex, projection, [-hw, -hh + 2 * hh * crop, 2 * hw, 2 * hh * (1 - crop)], uv);
  if (!withStatus) return;
  gl.enable(gl.BLEND);
  gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
  drawQuad(statusTex, projection, [-0.32, -hh + 0.02, 0.64, 0.125], [0, 0, 1, 1]);
  gl.disable(gl.BLEND);
}

function perspective(fovy, aspect) {
  const f = 1 / Math.tan(fovy / 2), n = 0.05, far = 10;
  return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + n) / (n - far), -1,
    0, 0, (2 * far * n) / (n - far), 0]);
}

// ---- the operator's input --------------------------------------------------------------------
let seq = 0;
const kA = 1, kB = 2, kX = 4, kY = 8;
const kHead = 1, kLeft = 2, kRight = 4;
const identity = () => [0, 0, 0, 0, 0, 0, 1];

function sendPose(head, left, right, tracked, trigger, grip, buttons) {
  const m = { type: 'pose', seq: ++seq, t: performance.now(), head, left, right, tracked, trigger, grip, buttons };
  const text = JSON.stringify(m);
  if (channel && channel.readyState === 'open') {
    channel.send(text);
    state.posesOnChannel++;
  } else {
    send(m);
  }
  state.posesSent++;
}

const poseArray = (t) => [t.position.x, t.position.y, t.position.z,
  t.orientation.x, t.orientation.y, t.orientation.z, t.orientation.w];

// Desktop: the mouse turns the head (yaw about +y, then pitch about +x), keys move it.
const desk = { yaw: 0, pitch: 0, x: 0, y: 1.6, z: 0, keys: new Set(), press: 0, drag: null };
canvas.addEventListener('pointerdown', (e) => { desk.drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
canvas.addEventListener('pointerup', () => { desk.drag = null; });
canvas.addEventListener('pointermove', (e) => {
  if (!desk.drag) return;
  desk.yaw -= (e.clientX - desk.drag[0]) * 0.004;
  desk.pitch = Math.max(-1.2, Math.min(1.2, desk.pitch - (e.clientY - desk.drag[1]) * 0.004));
  desk.drag = [e.clientX, e.clientY];
});
addEventListener('keydown', (e) => {
  if (e.target.tagName === 'BUTTON') return;
  desk.keys.add(e.code);
  if (e.code === 'Enter' || e.code === 'NumpadEnter') desk.press |= kA;
  if (e.code === 'Backspace') desk.press |= kB;
  if (e.code === 'Delete') desk.press |= kY;
  if (e.code === 'KeyR') Object.assign(desk, { yaw: 0, pitch: 0, x: 0, y: 1.6, z: 0 });
  // Shared control with the leader arms (a foot pedal sends these): take that arm, or hand it back.
  const sh = state.status?.teleop?.shared;
  if (sh && (e.code === 'BracketLeft' || e.code === 'BracketRight')) {
    const side = e.code === 'BracketLeft' ? 'left' : 'right';
    send({ type: 'request', what: `${sh[side] === 'policy' ? 'take' : 'give'}_${side}` });
  }
});
addEventListener('keyup', (e) => desk.keys.delete(e.code));

function desktopPose(dt) {
  const k = desk.keys, v = 0.3 * dt;  // 0.3 m/s
  const fx = -Math.sin(desk.yaw), fz = -Math.cos(desk.yaw);
  if (k.has('KeyW')) { desk.x += fx * v; desk.z += fz * v; }
  if (k.has('KeyS')) { desk.x -= fx * v; desk.z -= fz * v; }
  if (k.has('KeyD')) { desk.x -= fz * v; desk.z += fx * v; }
  if (k.has('KeyA')) { desk.x += fz * v; desk.z -= fx * v; }
  if (k.has('KeyE')) desk.y += v;
  if (k.has('KeyQ')) desk.y -= v;
  const cy = Math.cos(desk.yaw / 2), sy = Math.sin(desk.yaw / 2);
  const cp = Math.cos(desk.pitch / 2), sp = Math.sin(desk.pitch / 2);
  const q = [cy * sp, sy * cp, -sy * sp, cy * cp];  // yaw(y) * pitch(x)
  const grip = k.has('Space') ? 1 : 0;
  const buttons = desk.press;
  desk.press = 0;
  sendPose([desk.x, desk.y, desk.z, ...q], identity(), identity(), kHead,
    [k.has('KeyF') ? 1 : 0, k.has('KeyJ') ? 1 : 0], [grip, grip], buttons);
}

let lastDesk = 0;
function desktopFrame(now) {
  if (state.xr) return;
  requestAnimationFrame(desktopFrame);
  const dt = lastDesk ? Math.min(0.1, (now - lastDesk) / 1000) : 0;
  lastDesk = now;
  if (state.connected) desktopPose(dt);
  uploadEyes(now);
  if (!gl) return;  // drawn flat by uploadEyes
  drawStatusTexture();
  gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  gl.clearColor(0, 0, 0, 1);
  gl.clear(gl.COLOR_BUFFER_BIT);
  const w = state.welcome, fovy = ((w && w.fovy_deg) || 66.21) * Math.PI / 180;
  const half = canvas.width / 2;
  const projection = perspective(fovy * 1.02, half / canvas.height);
  for (const [i, eye] of [[0, 'left'], [1, 'right']]) {
    gl.viewport(i * half, 0, half, canvas.height);
    drawEye(projection, eye, false);
  }
}

// ---- immersive VR ----------------------------------------------------------------------------
let xrSession = null, xrSpace = null;

async function enterXr() {
  try {
    xrSession = await navigator.xr.requestSession('immersive-vr', { requiredFeatures: ['local'] });
  } catch (e) {
    state.errors.push(`xr: ${e}`);
    $('enter-xr').textContent = `VR refused (${e.name || e})`;
    return;
  }
  state.xr = true;
  await gl.makeXRCompatible();
  xrSession.updateRenderState({ baseLayer: new XRWebGLLayer(xrSession, gl) });
  xrSpace = await xrSession.requestReferenceSpace('local');
  xrSession.addEventListener('end', () => {
    xrSession = null;
    state.xr = false;
    requestAnimationFrame(desktopFrame);
  });
  xrSession.requestAnimationFrame(xrFrame);
}

function xrFrame(now, frame) {
  const session = frame.session;
  session.requestAnimationFrame(xrFrame);
  state.xrFrames++;
  const viewer = frame.getViewerPose(xrSpace);
  if (viewer && state.connected) {
    let tracked = kHead, buttons = 0;
    const hands = { left: identity(), right: identity() };
    const trigger = [0, 0], grip = [0, 0];
    for (const src of session.inputSources) {
      if (!src.gripSpace || (src.handedness !== 'left' && src.handedness !== 'right')) continue;
      const p = frame.getPose(src.gripSpace, xrSpace);
      const side = src.handedness === 'left' ? 0 : 1;
      if (p) {
        hands[src.handedness] = poseArray(p.transform);
        tracked |= side ? kRight : kLeft;
      }
      const b = src.gamepad ? src.gamepad.buttons : [];
      trigger[side] = b[0] ? b[0].value : 0;
      grip[side] = b[1] ? b[1].value : 0;
      if (b[4] && b[4].pressed) buttons |= side ? kA : kX;
      if (b[5] && b[5].pressed) buttons |= side ? kB : kY;
    }
    sendPose(poseArray(viewer.transform), hands.left, hands.right, tracked, trigger, grip, buttons);
  }
  uploadEyes(now);
  drawStatusTexture();
  const layer = session.renderState.baseLayer;
  gl.bindFramebuffer(gl.FRAMEBUFFER, layer.framebuffer);
  gl.clearColor(0, 0, 0, 1);
  gl.clear(gl.COLOR_BUFFER_BIT);
  if (!viewer) return;
  for (const view of viewer.views) {
    const vp = layer.getViewport(view);
    gl.viewport(vp.x, vp.y, vp.width, vp.height);
    drawEye(view.projectionMatrix, view.eye, true);
  }
}

// ---- status ----------------------------------------------------------------------------------
const deg = (rad) => (rad * 180 / Math.PI).toFixed(0);

// What to do to be level with the camera, in the operator's terms: which way and how far, and
// on a desktop how far to drag (the drag turns 0.004 rad a pixel).
function levelHint(t) {
  if (!t.input) return 'waiting for the head pose';
  const off = t.head_pitch_off_rad || 0;
  const way = off > 0 ? 'down' : 'up';
  if (Math.abs(off) < 0.02) return `level your head with the camera (${deg(t.head_error_rad)}° off)`;
  return state.xr
    ? `tilt your head ${way} ${deg(Math.abs(off))}° to level it with the camera`
    : `drag the view ${way} about ${(Math.abs(off) / 0.004).toFixed(0)} px to level it with the camera (${deg(Math.abs(off))}°)`;
}

function onStatus(m) {
  state.status = m;
  const t = m.teleop;
  const flags = [];
  let phase = 'between episodes';
  if (t) {
    phase = `${t.phase}${t.episode ? ` (episode ${t.episode})` : ''}, tick ${t.tick}` +
      (t.stage >= 0 ? `, stage ${t.stage}` : '');
    if (t.phase === 'waiting') flags.push(t.start_ready ? `ready: press ${state.xr ? 'A' : 'Enter'} to start` : levelHint(t));
    if (t.phase === 'recording') flags.push(`recording ${(t.episode_ticks).toString()} ticks`);
    // Shared control: who commands each arm (hold a grip to take that arm, let go to hand back).
    if (t.shared) {
      [0, 1].forEach((k) => {
        if (t.hands_engaged[k] && !t.shared.grip_caught[k])
          flags.push(`${k ? 'right' : 'left'} gripper held: bring the trigger to it`);
      });
    }
    if (!t.input) flags.push('no input yet');
    else if (t.stale) flags.push(`stale input (${t.age_ms.toFixed(0)} ms)`);
    if (t.head_engaged) flags.push('head engaged'); else flags.push('head held');
    if (t.hands_engaged[0] || t.hands_engaged[1]) flags.push(`hands ${t.hands_engaged[0] ? 'L' : '-'}${t.hands_engaged[1] ? 'R' : '-'}`);
    if (t.head_out_of_sync && t.phase !== 'waiting')
      flags.push(`head out of sync (${(t.head_error_m * 100).toFixed(1)} cm, ${deg(t.head_error_rad)}°)`);
    if (t.hands_out_of_sync[0] || t.hands_out_of_sync[1]) flags.push('hand out of sync');
  }
  $('phase').textContent = phase;
  const sh = t && t.shared;
  // A leader takeover waits for the leader to be with its follower: how far, and on which joint.
  const hand = (k, side) => sh[side] !== 'pending' ? sh[side]
    : `pending (bring the leader ${deg(sh.leader_offset_rad[k])}° at the ${sh.leader_offset_joint[k]})`;
  $('commander').textContent = sh
    ? `commands: left ${hand(0, 'left')}, right ${hand(1, 'right')}, camera ${sh.av}` : '';
  $('commander').className = sh && [sh.left, sh.right, sh.av].some((w) => w !== 'policy') ? 'warn' : 'good';
  $('phase').className = t && t.phase === 'recording' ? 'bad' : t && t.phase === 'waiting' ? 'warn' : 'good';
  $('flags').textContent = flags.join(' · ');
  const l = m.latency;
  $('latency').textContent = l.capture_to_decoded_p50 > 0
    ? `capture→decoded ${l.capture_to_decoded_p50.toFixed(0)} ms, pose→host ${l.pose_sent_to_received_p50.toFixed(1)} ms` : '';
  if (m.video && m.video.mode !== state.video && m.video.mode === 'jpeg') {
    state.video = 'jpeg';
    state.videoWhy = m.video.why;
    showVideoMode();
  }
  statusDirty = true;
}

$('start').onclick = () => send({ type: 'request', what: 'start' });
$('stop').onclick = () => send({ type: 'request', what: 'stop' });
$('discard').onclick = () => send({ type: 'request', what: 'discard' });
$('enter-xr').onclick = () => enterXr();

// ---- start -----------------------------------------------------------------------------------
if (gl) {
  try {
    setupGl();
  } catch (e) {
    state.errors.push(`webgl: ${e}`);
  }
}
if (!gl) $('enter-xr').title = 'needs WebGL 2, which this browser does not give';
if (navigator.xr && gl) {
  navigator.xr.isSessionSupported('immersive-vr').then((ok) => {
    $('enter-xr').disabled = !ok;
    if (!ok) $('enter-xr').title = 'this browser has no immersive VR';
  });
}
showVideoMode();
connect();
requestAnimationFrame(desktopFrame);
