// Drives web/index.html in headless Chromium: draws a character with
// synthetic pointer events, sets the dynamics, presses "Write it", reads the
// page's request, result and timings, opens a damaged model and reads the
// message, and takes a screenshot. Prints one JSON object on stdout;
// web/tests/browser.rs checks it against the native runtime.
//
// node web/tests/page.mjs [--screenshot FILE] [--damaged FILE] [--demo FILE]
import { readFileSync } from 'node:fs';
import { STROKES, draw, launch, openPage, serve, setDynamics } from './harness.mjs';

const args = process.argv.slice(2);
const option = (name) => {
  const i = args.indexOf(name);
  return i >= 0 ? args[i + 1] : undefined;
};

const server = await serve();
const browser = await launch();
const out = {};
try {
  const { page, logs } = await openPage(browser, server.url);
  // The page opens with an example already written.
  await page.waitForFunction(() => window.icrl.writes >= 1 || window.icrl.error, null, { timeout: 60000 });
  out.example = await page.evaluate(() => ({ request: window.icrl.lastRequest, run: window.icrl.lastRun }));
  const before = await page.evaluate(() => window.icrl.writes);
  // A demo file, rolled out in the page as `icrl-run --demo` rolls it out.
  const demo = option('--demo');
  if (demo) out.demo_rollout = await page.evaluate((text) => window.icrl.runDemo(text), readFileSync(demo, 'utf8'));
  await draw(page, STROKES);
  await setDynamics(page, { rotation: 40, zoom: 1.15, shear: -0.2, shiftx: 0.03, shifty: -0.02 }, 5);
  await page.locator('#write').click();
  await page.waitForFunction((n) => window.icrl.writes > n || window.icrl.error, before, { timeout: 60000 });
  Object.assign(out, await page.evaluate(() => ({
    request: window.icrl.lastRequest, run: window.icrl.lastRun, timings: window.icrl.timings,
    error: window.icrl.error, status: document.getElementById('status').textContent,
    one_distance_shown: document.getElementById('one-distance').textContent,
    attempt_distances_shown: [...document.querySelectorAll('.attempt-distance')].map((e) => e.textContent),
  })));
  await page.waitForFunction(() => window.icrl.timings.animated, null, { timeout: 10000 });
  const shot = option('--screenshot');
  if (shot) await page.screenshot({ path: shot, fullPage: true });

  // A damaged model: the message, and the page still writes.
  const damaged = option('--damaged');
  if (damaged) {
    await page.locator('#file').setInputFiles(damaged);
    await page.waitForFunction(() => window.icrl.error, null, { timeout: 30000 });
    out.damaged_status = await page.evaluate(() => document.getElementById('status').textContent);
    await page.locator('#write').click();
    await page.waitForFunction(() => !window.icrl.error, null, { timeout: 30000 });
    out.after_damaged_status = await page.evaluate(() => document.getElementById('status').textContent);
  }
  out.logs = logs;
} finally {
  await browser.close();
  server.close();
}
process.stdout.write(JSON.stringify(out) + '\n');
