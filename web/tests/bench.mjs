// The page's benchmark (web/bench.sh runs it beside the native runtime):
// the download as served with gzip, load to first written character over
// fresh page loads, and the time of one write (one-shot and zero-shot
// rollouts) over repeated presses. Prints one JSON object.
//
// node web/tests/bench.mjs [--loads N] [--writes N]
import { readFileSync } from 'node:fs';
import { gzipSync } from 'node:zlib';
import { fileURLToPath } from 'node:url';
import { STROKES, draw, launch, openPage, serve, setDynamics } from './harness.mjs';

const args = process.argv.slice(2);
const count = (name, fallback) => {
  const i = args.indexOf(name);
  return i >= 0 ? Number(args[i + 1]) : fallback;
};
const LOADS = count('--loads', 5);
const WRITES = count('--writes', 15);
const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];

// What the page downloads: the document, its two scripts and the module
// (the default model is inside the module).
const web = fileURLToPath(new URL('..', import.meta.url));
const files = ['index.html', 'app.js', 'icrl.js', 'pkg/icrl_web.wasm'];
const sizes = Object.fromEntries(files.map((f) => {
  const bytes = readFileSync(web + f);
  return [f, { raw: bytes.length, gzip: gzipSync(bytes).length }];
}));

const server = await serve();
const browser = await launch();
const loads = [];
let request = null;
const writes = [];
try {
  for (let i = 0; i < LOADS; i++) {
    const { page } = await openPage(browser, server.url);
    await draw(page, STROKES);
    await setDynamics(page, { rotation: 40, zoom: 1.15, shear: -0.2, shiftx: 0.03, shifty: -0.02 }, 5);
    await page.locator('#write').click();
    await page.waitForFunction(() => window.icrl.lastRun || window.icrl.error, null, { timeout: 60000 });
    const t = await page.evaluate(() => window.icrl.timings);
    // From navigation to the first written character, less the time the
    // test spent drawing: the page's ready time plus its first write.
    loads.push({ ready_ms: t.ready, first_write_ms: t.write_ms, load_to_first_written_ms: t.ready + t.write_ms });
    request = await page.evaluate(() => window.icrl.lastRequest);
    if (i === LOADS - 1) {
      for (let k = 0; k < WRITES; k++) {
        await page.locator('#write').click();
        await page.waitForFunction((n) => window.icrl.writes >= n, k + 2, { timeout: 60000 });
        writes.push(await page.evaluate(() => window.icrl.timings.write_ms));
      }
    }
    await page.close();
  }
} finally {
  await browser.close();
  server.close();
}
const gzip = Object.values(sizes).reduce((a, s) => a + s.gzip, 0);
process.stdout.write(JSON.stringify({
  chromium: browser.version(),
  sizes, download_gzip_bytes: gzip,
  loads, load_to_first_written_ms_median: median(loads.map((l) => l.load_to_first_written_ms)),
  writes_ms: writes, write_ms_median: median(writes),
  request,
}) + '\n');
