// The page: a drawing pad, the hidden dynamics, and four panels (the
// demonstration, the goal, the policy's one-shot and zero-shot writing).
// window.icrl exposes the last run and the timings to the browser test
// (web/tests/page.mjs).
import { Runtime } from './icrl.js';

const $ = (id) => document.getElementById(id);
// Okabe and Ito's palette, as in the project's pictures: one colour a stroke.
const PALETTE = ['#0072b2', '#e69f00', '#009e73', '#d55e00', '#cc79a7', '#56b4e9'];
const state = { strokes: [], current: null, runtime: null, animation: 0 };
const icrl = (window.icrl = { lastRun: null, lastRequest: null, timings: {}, error: null, writes: 0 });
// A demo file's rollout, for the browser test's comparison with `icrl-run --demo`.
icrl.runDemo = (text) => state.runtime.runDemo(text);
icrl.timings.start = performance.now();

function status(text, error = false) {
  $('status').textContent = text;
  $('status').className = error ? 'error' : '';
  icrl.error = error ? text : null;
}

// The drawing pad: pointer events, so mouse, pen and touch all draw.
function padPoint(e) {
  const r = $('pad').getBoundingClientRect();
  return [e.clientX - r.left, e.clientY - r.top];
}

function drawPad() {
  const c = $('pad').getContext('2d');
  c.fillStyle = '#fff';
  c.fillRect(0, 0, 320, 320);
  c.lineWidth = 6;
  c.lineCap = c.lineJoin = 'round';
  state.strokes.forEach((s, k) => {
    c.strokeStyle = PALETTE[k % PALETTE.length];
    c.beginPath();
    s.forEach(([x, y], i) => (i ? c.lineTo(x, y) : c.moveTo(x, y)));
    if (s.length === 1) c.lineTo(s[0][0] + 0.1, s[0][1]);
    c.stroke();
  });
  $('strokes').textContent = state.strokes.length;
  $('write').disabled = !state.runtime || state.strokes.length === 0;
}

$('pad').addEventListener('pointerdown', (e) => {
  $('pad').setPointerCapture(e.pointerId);
  state.current = [padPoint(e)];
  state.strokes.push(state.current);
  drawPad();
});
$('pad').addEventListener('pointermove', (e) => {
  if (!state.current) return;
  state.current.push(padPoint(e));
  drawPad();
});
for (const end of ['pointerup', 'pointercancel']) {
  $('pad').addEventListener(end, () => (state.current = null));
}
$('clear').addEventListener('click', () => {
  state.strokes = [];
  drawPad();
});

// The dynamics: sliders, or drawn at random from the ranges of the
// environment's default augmentation (shift: 10 pixels of 105).
const SLIDERS = ['rotation', 'zoom', 'shear', 'shiftx', 'shifty'];
function showSliders() {
  for (const id of SLIDERS) document.querySelector(`output[for=${id}]`).textContent = $(id).value;
}
SLIDERS.forEach((id) => $(id).addEventListener('input', showSliders));
$('random').addEventListener('click', () => {
  const u = (lo, hi) => lo + Math.random() * (hi - lo);
  $('rotation').value = Math.round(u(-180, 180));
  $('zoom').value = u(0.7, 1.3).toFixed(2);
  $('shear').value = u(-0.4, 0.4).toFixed(2);
  $('shiftx').value = u(-0.095, 0.095).toFixed(3);
  $('shifty').value = u(-0.095, 0.095).toFixed(3);
  showSliders();
});
function dynamicsSpec() {
  const v = (id) => Number($(id).value);
  return `rotation=${v('rotation')},shear=${v('shear')},zoom=${v('zoom')},shift=${v('shiftx')}:${v('shifty')}`;
}

// Panels: the goal image (ink dark on white), and strokes over it.
function drawGoal(canvas, pixels, size, faded) {
  const c = canvas.getContext('2d');
  const img = c.createImageData(size, size);
  for (let i = 0; i < size * size; i++) {
    let g = 255 * (1 - Math.min(1, Math.max(0, pixels[i])));
    if (faded) g = 255 - (255 - g) / 3;
    img.data.set([g, g, g, 255], 4 * i);
  }
  const tmp = new OffscreenCanvas(size, size);
  tmp.getContext('2d').putImageData(img, 0, 0);
  c.imageSmoothingEnabled = false;
  c.drawImage(tmp, 0, 0, canvas.width, canvas.height);
}

function drawStrokes(canvas, pens, lifts, upTo) {
  const c = canvas.getContext('2d');
  const w = canvas.width;
  c.lineWidth = 3;
  c.lineCap = c.lineJoin = 'round';
  let stroke = -1;
  for (let t = 0; t < Math.min(upTo, pens.length); t++) {
    const [x, y] = pens[t];
    if (lifts[t]) {
      stroke++;
      c.fillStyle = PALETTE[stroke % PALETTE.length];
      c.beginPath();
      c.arc(x * w, y * w, 3.5, 0, 2 * Math.PI);
      c.fill();
    } else if (t > 0) {
      c.strokeStyle = PALETTE[Math.max(stroke, 0) % PALETTE.length];
      c.beginPath();
      c.moveTo(pens[t - 1][0] * w, pens[t - 1][1] * w);
      c.lineTo(x * w, y * w);
      c.stroke();
    }
  }
}

function show(run) {
  cancelAnimationFrame(state.animation);
  const s = run.image_size;
  drawGoal($('demo'), run.demo_goal, s, true);
  drawStrokes($('demo'), run.demo_pens, run.demo_lifts, Infinity);
  drawGoal($('goal'), run.query_goal, s, false);
  $('one-distance').textContent = run.one_shot.distance.toFixed(3);
  $('zero-distance').textContent = run.zero_shot.distance.toFixed(3);
  // The attempts row: one panel an attempt.
  const row = $('attempts');
  row.replaceChildren(...run.attempts.map((w, k) => {
    const fig = document.createElement('figure');
    fig.className = 'panel';
    fig.innerHTML = `<canvas id="attempt-${k}" width="176" height="176"></canvas><figcaption>attempt ${k + 1}: <span class="attempt-distance">${w.distance.toFixed(3)}</span></figcaption>`;
    return fig;
  }));
  $('attempts-note').textContent = run.trained_on_attempts
    ? `Played by ${run.attempts_model}, trained on its own attempts: no demonstration, each attempt after its earlier attempts and their rewards, the learning curve from reward alone.`
    : `Played by ${run.attempts_model}, which was trained on demonstrations and leaves the reward channel unused.`;
  const written = [['one', run.one_shot], ['zero', run.zero_shot], ...run.attempts.map((w, k) => [`attempt-${k}`, w])];
  // The writing, step by step: about 1.5 s for the whole episode.
  const h = run.one_shot.pens.length;
  const began = performance.now();
  const frame = (now) => {
    const t = Math.min(h, 1 + Math.floor(((now - began) / 1500) * h));
    for (const [id, w] of written) {
      drawGoal($(id), run.query_goal, s, true);
      drawStrokes($(id), w.pens, w.lifts, t);
    }
    if (t < h) state.animation = requestAnimationFrame(frame);
    else icrl.timings.animated = performance.now();
  };
  state.animation = requestAnimationFrame(frame);
}

// A panic inside the module aborts it (a trap): the page starts a fresh one
// with the default model rather than keep a broken instance.
async function recover(e) {
  if (!(e instanceof WebAssembly.RuntimeError)) return '';
  state.runtime = await Runtime.load();
  $('model').textContent = state.runtime.loadDefault().model;
  return ' (the runtime was restarted with the default model)';
}

// Writes the pad's drawing (or `strokes`) under the sliders' dynamics.
async function writeIt(strokes = state.strokes) {
  const request = { strokes, dynamics: dynamicsSpec(), seed: Number($('seed').value) || 0 };
  try {
    const t0 = performance.now();
    const run = state.runtime.write(request);
    icrl.timings.write_ms = performance.now() - t0;
    icrl.timings.first_written ??= performance.now();
    icrl.lastRequest = request;
    icrl.lastRun = run;
    icrl.writes += 1;
    show(run);
    status(`Written in ${icrl.timings.write_ms.toFixed(0)} ms: one-shot distance ${run.one_shot.distance.toFixed(3)}, zero-shot ${run.zero_shot.distance.toFixed(3)}.`);
  } catch (e) {
    status(`Could not write it: ${e.message}${await recover(e)}`, true);
  }
}
$('write').addEventListener('click', () => writeIt());

// What the page shows before anything is drawn: a two-stroke example, written.
const EXAMPLE = [
  [[90, 70], [90, 160], [95, 240], [170, 245], [240, 240]],
  [[170, 90], [215, 110], [250, 150]],
];

$('file').addEventListener('change', async () => {
  const file = $('file').files[0];
  if (!file) return;
  try {
    const { model } = state.runtime.loadModel(await file.arrayBuffer());
    $('model').textContent = model;
    status(`Loaded ${file.name}: ${model}.`);
  } catch (e) {
    const restarted = await recover(e);
    const kept = restarted || ' (the model before it stays)';
    status(`${file.name} was not loaded${kept}: ${e.message}`, true);
  }
});

showSliders();
drawPad();
try {
  state.runtime = await Runtime.load();
  $('model').textContent = state.runtime.loadDefault().model;
  icrl.timings.ready = performance.now();
  drawPad();
  await writeIt(EXAMPLE);
  if (!icrl.error) status('An example, written: draw your own character, then press "Write it".');
} catch (e) {
  status(`The runtime did not load: ${e.message}`, true);
}
