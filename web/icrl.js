// The hand-written loader of web/pkg/icrl_web.wasm: plain extern "C" exports
// over the module's memory (web/src/wasm_api.rs), no wasm-bindgen.

// The module imports one function: entropy for tract's random number
// generators, from the browser's crypto (web/src/wasm_api.rs).
function imports(memory) {
  return {
    env: {
      icrl_fill_random(ptr, len) {
        const out = new Uint8Array(memory().buffer, ptr, len);
        // getRandomValues fills at most 65536 bytes a call.
        for (let i = 0; i < len; i += 65536) crypto.getRandomValues(out.subarray(i, i + 65536));
      },
    },
  };
}

export class Runtime {
  static async load(url = new URL('./pkg/icrl_web.wasm', import.meta.url)) {
    let exports = null;
    const wanted = imports(() => exports.memory);
    const response = fetch(url);
    // Compiling while the module downloads, where the server says it is wasm.
    const { instance } = await WebAssembly.instantiateStreaming(response, wanted).catch(async () =>
      WebAssembly.instantiate(await (await fetch(url)).arrayBuffer(), wanted));
    exports = instance.exports;
    return new Runtime(instance);
  }

  constructor(instance) {
    this.instance = instance;
    this.exports = instance.exports;
  }

  // Calls an export with bytes in; returns the parsed JSON answer, or throws
  // an Error carrying the runtime's message.
  call(name, input) {
    const e = this.exports;
    let ptr = 0;
    let len = 0;
    if (input !== undefined) {
      len = input.length;
      ptr = e.icrl_alloc(len);
      new Uint8Array(e.memory.buffer, ptr, len).set(input);
    }
    let code;
    try {
      code = input === undefined ? e[name]() : e[name](ptr, len);
    } finally {
      if (input !== undefined) e.icrl_free(ptr, len);
    }
    const out = new Uint8Array(e.memory.buffer, e.icrl_output_ptr(), e.icrl_output_len());
    const text = new TextDecoder().decode(out);
    if (code !== 0) throw new Error(text);
    return JSON.parse(text);
  }

  loadDefault() {
    return this.call('icrl_load_default');
  }

  // The bytes of an .onnx file; its seal is checked in the module.
  loadModel(bytes) {
    return this.call('icrl_load', new Uint8Array(bytes));
  }

  // One-shot ICRL on a demo file's text, as `icrl-run --demo` runs it.
  runDemo(text) {
    return this.call('icrl_run_demo', new TextEncoder().encode(text));
  }

  // { strokes: [[[x, y], ...], ...], dynamics: "rotation=..,shear=..,zoom=..,shift=X:Y" | null, seed }
  write(request) {
    return this.call('icrl_write', new TextEncoder().encode(JSON.stringify(request)));
  }
}
