// What the browser test and the benchmark share: a static server for the
// folder web/ on the loopback, and headless Chromium (Debian's) through
// playwright-core.
import { createServer } from 'node:http';
import { readFile } from 'node:fs/promises';
import { extname, join, normalize } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const root = fileURLToPath(new URL('..', import.meta.url));
const TYPES = { '.html': 'text/html', '.js': 'text/javascript', '.wasm': 'application/wasm', '.onnx': 'application/octet-stream' };

// Serves web/; resolves to { url, close }.
export async function serve() {
  const server = createServer(async (req, res) => {
    const path = normalize(decodeURIComponent(new URL(req.url, 'http://x').pathname));
    const file = join(root, path === '/' ? 'index.html' : path);
    if (!file.startsWith(root)) return res.writeHead(403).end();
    try {
      const body = await readFile(file);
      res.writeHead(200, { 'content-type': TYPES[extname(file)] ?? 'application/octet-stream' }).end(body);
    } catch {
      res.writeHead(404).end();
    }
  });
  await new Promise((ok) => server.listen(0, '127.0.0.1', ok));
  return { url: `http://127.0.0.1:${server.address().port}/`, close: () => server.close() };
}

// Run as root, Chromium needs --no-sandbox; the background-networking flags
// keep it from calling hosts this network refuses. playwright gives it a
// fresh profile folder of its own (the user-data-dir).
export function launch() {
  return chromium.launch({
    executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync'],
  });
}

// Opens the page and waits until the runtime and the default model are loaded.
export async function openPage(browser, url) {
  const page = await browser.newPage({ viewport: { width: 1000, height: 720 } });
  const logs = [];
  page.on('console', (m) => logs.push(m.text()));
  page.on('pageerror', (e) => logs.push(`page error: ${e.message}`));
  await page.goto(url);
  await page.waitForFunction(() => window.icrl && (window.icrl.timings.ready || window.icrl.error), null, { timeout: 60000 });
  const error = await page.evaluate(() => window.icrl.error);
  if (error) throw new Error(`${error}\n${logs.join('\n')}`);
  return { page, logs };
}

// Draws strokes on the pad with the mouse's pointer events.
export async function draw(page, strokes) {
  const pad = await page.locator('#pad').boundingBox();
  for (const s of strokes) {
    await page.mouse.move(pad.x + s[0][0], pad.y + s[0][1]);
    await page.mouse.down();
    for (const [x, y] of s.slice(1)) await page.mouse.move(pad.x + x, pad.y + y, { steps: 4 });
    await page.mouse.up();
  }
}

// An L and a bar, in the pad's pixels.
export const STROKES = [
  [[60, 60], [60, 140], [60, 220], [120, 230], [200, 240]],
  [[140, 80], [200, 90], [260, 100]],
];

// Sets the dynamics sliders and the noise seed.
export async function setDynamics(page, values, seed) {
  for (const [id, v] of Object.entries(values)) await page.locator(`#${id}`).fill(String(v));
  await page.locator('#seed').fill(String(seed));
}
