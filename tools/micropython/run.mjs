#!/usr/bin/env node
// Run Robbit's firmware inside a real MicroPython (WebAssembly port, pinned in
// package.json) under Node.
//
//   node run.mjs [options] SCRIPT.py [ARG ...]   run a file (SCRIPT "-" reads stdin)
//   node run.mjs [options] -c CODE [ARG ...]     run a source string
//   node run.mjs [options] --session             line protocol on stdin/stdout
//
// Options:
//   --heapsize N[k|m]   MicroPython heap (default 1m)
//   --root DIR          repository root (default: two levels above this file)
//   --mount SRC=DEST    copy every .py and .mpy under SRC (relative to --root) into the
//                       interpreter's in-memory FS at DEST; repeatable. Default:
//                       firmware=/firmware. "/" is put first on sys.path, so packages
//                       import by their repository names (firmware.ticks ...).
//                       (The package has no NODEFS, hence a copy, made at start-up.)
//
// Exit status of a script run: 0, the SystemExit code, 1 on an uncaught Python
// exception (traceback on stderr), 2 on a usage error.
//
// Session protocol: one request per line, one or more reply lines per request.
//   host -> node
//     E <json string>      exec the code in __main__
//     C <name> <text>      call __main__.<name>(text) with the rest of the line; the
//                          function returns a one-line str, an int or None
//     I <name> <i0> <i1>.. call __main__.<name>(i0, i1, ...) with int32 arguments
//                          (space-separated decimal); same reply as C
//     Q                    quit
//   node -> host
//     READY <version> heap=<bytes>   once, at start
//     O <json string>      text the Python code printed (before its reply)
//     K                    exec done
//     R <text>             return value of a call
//     X <json string>      Python exception (type, message, traceback) or a bad request
// The call path is plain text so that a tick of integers costs one short line each way;
// requests are served strictly in order by a blocking read loop (no event-loop hop).

import fs from "node:fs";
import path from "node:path";
import { StringDecoder } from "node:string_decoder";
import { fileURLToPath } from "node:url";
import { loadMicroPython } from "@micropython/micropython-webassembly-pyscript";

const HERE = path.dirname(fileURLToPath(import.meta.url));

function usage(msg) {
  process.stderr.write(`run.mjs: ${msg}\n`);
  process.exit(2);
}

function parseSize(text) {
  const m = /^(\d+)([kKmM]?)$/.exec(text || "");
  if (!m) usage(`bad --heapsize ${JSON.stringify(text)} (expected e.g. 262144, 256k, 1m)`);
  const scale = { "": 1, k: 1024, m: 1048576 }[m[2].toLowerCase()];
  return parseInt(m[1], 10) * scale;
}

function parseArgs(argv) {
  const opt = { heapsize: 1048576, root: path.resolve(HERE, "..", ".."), mounts: [], session: false,
    script: null, code: null, args: [] };
  let i = 0;
  for (; i < argv.length; i++) {
    const a = argv[i];
    if (a === "--heapsize") opt.heapsize = parseSize(argv[++i]);
    else if (a === "--root") opt.root = path.resolve(argv[++i] || usage("--root needs a directory"));
    else if (a === "--mount") {
      const spec = argv[++i] || "";
      const eq = spec.indexOf("=");
      if (eq <= 0 || !spec.slice(eq + 1).startsWith("/")) usage(`bad --mount ${JSON.stringify(spec)} (expected SRC=/DEST)`);
      opt.mounts.push([spec.slice(0, eq), spec.slice(eq + 1)]);
    } else if (a === "--session") opt.session = true;
    else if (a === "-c") { opt.code = argv[++i]; if (opt.code === undefined) usage("-c needs code"); i++; break; }
    else if (a.startsWith("--")) usage(`unknown option ${a}`);
    else { opt.script = a; i++; break; }
  }
  opt.args = argv.slice(i);
  if (!opt.mounts.length) opt.mounts.push(["firmware", "/firmware"]);
  if (!opt.session && opt.script === null && opt.code === null) usage("nothing to run: give SCRIPT.py, -c CODE or --session");
  return opt;
}

// Copy the .py and .mpy files of a host tree into MEMFS (the package has no NODEFS).
function copyTree(FS, srcDir, destDir) {
  FS.mkdirTree(destDir);
  for (const ent of fs.readdirSync(srcDir, { withFileTypes: true })) {
    if (ent.name === "__pycache__" || ent.name.startsWith(".")) continue;
    const src = path.join(srcDir, ent.name);
    const dest = destDir + "/" + ent.name;
    if (ent.isDirectory()) copyTree(FS, src, dest);
    else if (ent.isFile() && (ent.name.endsWith(".py") || ent.name.endsWith(".mpy"))) FS.writeFile(dest, fs.readFileSync(src));
  }
}

// Parent directories of a mount become packages: MicroPython needs no __init__.py for
// them, but an empty one keeps the layout identical to the repository's.
function ensureParents(FS, dest) {
  const parts = dest.split("/").filter(Boolean);
  let cur = "";
  for (let k = 0; k < parts.length - 1; k++) {
    cur += "/" + parts[k];
    FS.mkdirTree(cur);
    try { FS.stat(cur + "/__init__.py"); } catch { FS.writeFile(cur + "/__init__.py", ""); }
  }
}

// The interpreter's output, byte by byte. Session mode frames it into O lines (the
// buffer grows); script mode passes ``autoFd`` and a full buffer is written out there.
class ByteSink {
  constructor(autoFd = null) { this.buf = Buffer.allocUnsafe(1 << 16); this.n = 0; this.autoFd = autoFd; }
  push(c) {
    if (this.n === this.buf.length) {
      if (this.autoFd !== null) this.flushTo(this.autoFd);
      else { const b = Buffer.allocUnsafe(this.buf.length * 2); this.buf.copy(b); this.buf = b; }
    }
    this.buf[this.n++] = c;
  }
  take() { const s = this.buf.toString("utf8", 0, this.n); this.n = 0; return s; }
  flushTo(fd) { writeAll(fd, this.buf, this.n); this.n = 0; }
}

function sleepMs(ms) { Atomics.wait(new Int32Array(new SharedArrayBuffer(4)), 0, 0, ms); }

// Blocking write of buf[0:n]; retries when the descriptor is non-blocking and full.
function writeAll(fd, buf, n) {
  let off = 0;
  while (off < n) {
    try { off += fs.writeSync(fd, buf, off, n - off); }
    catch (e) { if (e.code === "EAGAIN") sleepMs(1); else throw e; }
  }
}

function pyErrorText(err) {
  // PythonError carries the exception type and the formatted traceback.
  if (err && err.name === "PythonError") return String(err.message);
  return String(err && err.stack ? err.stack : err);
}

async function boot(opt, sink, stderrSink) {
  const mp = await loadMicroPython({
    heapsize: opt.heapsize,
    stdout: (c) => sink.push(c),
    stderr: (c) => stderrSink(c),
    linebuffer: false,
  });
  for (const [src, dest] of opt.mounts) {
    const abs = path.resolve(opt.root, src);
    if (!fs.existsSync(abs) || !fs.statSync(abs).isDirectory()) usage(`mount source is not a directory: ${abs}`);
    ensureParents(mp.FS, dest);
    copyTree(mp.FS, abs, dest);
  }
  const argv = JSON.stringify([opt.script || (opt.code !== null ? "-c" : "--session"), ...opt.args]);
  mp.runPython(`import sys\nsys.path[:] = ['/', '/lib', '']\nsys.argv[:] = ${argv}\ndel sys`);
  return mp;
}

function exitCodeOf(err) {
  // SystemExit reaches JS as a PythonError whose type is SystemExit; its code is the
  // last line of the message ("SystemExit: 3").
  if (!err || err.name !== "PythonError" || err.type !== "SystemExit") return null;
  const m = /SystemExit:?\s*(-?\d+)?\s*$/.exec(String(err.message).trim());
  return m && m[1] !== undefined ? parseInt(m[1], 10) : 0;
}

async function runScript(opt) {
  const out = new ByteSink(1);
  const err = new ByteSink(2);
  const mp = await boot(opt, out, (c) => err.push(c));
  let code = opt.code;
  if (code === null) code = fs.readFileSync(opt.script === "-" ? 0 : opt.script, "utf8");
  let status = 0;
  try {
    mp.runPython(code);
  } catch (e) {
    const sys = exitCodeOf(e);
    if (sys !== null) status = sys;
    else { status = 1; err.flushTo(2); fs.writeSync(2, pyErrorText(e).replace(/\n?$/, "\n")); }
  }
  out.flushTo(1);
  err.flushTo(2);
  process.exitCode = status;
}

async function runSession(opt) {
  const out = new ByteSink();
  const mp = await boot(opt, out, (c) => out.push(c));
  mp.runPython("import sys\n_v = '%d.%d.%d' % sys.implementation.version[:3]\ndel sys");
  const ver = mp.globals.get("_v");
  mp.globals.delete("_v");
  const calls = new Map(); // name -> cached function proxy, dropped on every exec
  const send = (s) => { const b = Buffer.from(s, "utf8"); writeAll(1, b, b.length); };
  const printed = () => (out.n ? "O " + JSON.stringify(out.take()) + "\n" : "");
  send(`READY ${ver} heap=${opt.heapsize}\n`);

  const handle = (line) => {
    const op = line.charCodeAt(0);
    if (op === 67 || op === 73) { // C or I
      const sp = line.indexOf(" ", 2);
      const name = sp < 0 ? line.slice(2) : line.slice(2, sp);
      const rest = sp < 0 ? "" : line.slice(sp + 1);
      let args;
      if (op === 67) args = [rest];
      else {
        args = rest.length ? rest.split(" ") : [];
        for (let k = 0; k < args.length; k++) {
          const v = Number(args[k]);
          // the JS -> MicroPython conversion keeps 32 bits only: refuse anything wider
          if (!Number.isInteger(v) || v < -2147483648 || v > 2147483647) return "X " + JSON.stringify(`ValueError: I argument ${k} is not an int32: ${args[k].slice(0, 24)}`) + "\n";
          args[k] = v;
        }
      }
      let fn = calls.get(name);
      if (fn === undefined) {
        fn = mp.globals.get(name);
        if (typeof fn !== "function") return printed() + "X " + JSON.stringify(`NameError: no callable ${name} in __main__`) + "\n";
        calls.set(name, fn);
      }
      try {
        const r = fn(...args);
        if (r === null || r === undefined) return printed() + "R\n";
        const t = typeof r === "string" ? r : (typeof r === "number" || typeof r === "boolean") ? String(r) : null;
        if (t === null || t.indexOf("\n") >= 0) return printed() + "X " + JSON.stringify(`TypeError: ${name} must return a one-line str, int or None`) + "\n";
        return printed() + "R " + t + "\n";
      } catch (e) {
        return printed() + "X " + JSON.stringify(pyErrorText(e)) + "\n";
      }
    }
    if (op === 69) { // E
      calls.clear();
      let code;
      try { code = JSON.parse(line.slice(2)); } catch (e) { return "X " + JSON.stringify("bad request: E needs a JSON string") + "\n"; }
      try {
        mp.runPython(code);
        return printed() + "K\n";
      } catch (e) {
        return printed() + "X " + JSON.stringify(pyErrorText(e)) + "\n";
      }
    }
    if (op === 81) { quit = true; return printed(); } // Q
    return "X " + JSON.stringify(`bad request: ${line.slice(0, 40)}`) + "\n";
  };

  // A blocking read loop: no event-loop hop between a request and its reply, which
  // keeps the round trip of a control tick small.
  const inBuf = Buffer.allocUnsafe(65536);
  const decoder = new StringDecoder("utf8");
  let pending = "";
  let quit = false;
  for (;;) {
    let n;
    try {
      n = fs.readSync(0, inBuf, 0, inBuf.length, null);
    } catch (e) {
      if (e.code === "EAGAIN") { sleepMs(1); continue; }
      if (e.code === "EOF") break;
      throw e;
    }
    if (n === 0) break;
    pending += decoder.write(inBuf.subarray(0, n)); // keeps a UTF-8 sequence split across reads
    let start = 0;
    let nl;
    let reply = "";
    while ((nl = pending.indexOf("\n", start)) >= 0) {
      const line = pending.slice(start, nl);
      start = nl + 1;
      if (line.length) reply += handle(line);
      if (quit) break;
    }
    pending = pending.slice(start);
    if (reply) send(reply);
    if (quit) break;
  }
  process.exit(0);
}

const opt = parseArgs(process.argv.slice(2));
if (opt.session) await runSession(opt);
else await runScript(opt);
