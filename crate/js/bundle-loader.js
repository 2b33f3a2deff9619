// Downloads a model bundle for Generator.fromUrl (crate/src/wasm/download.rs).
//
// Every file the manifest lists is fetched at once, with one combined progress.
// Files are kept in the Cache API under their URL and SHA-256 ("…/vae.safetensors?sha256=…"),
// so a second visit reads them from disk, works offline, and a new bundle (new
// checksums) replaces the old one: entries of the same folder whose checksum is no
// longer listed are deleted once the new bundle has been stored.
//
// Each downloaded file is checked once, with the platform's SHA-256
// (crypto.subtle) where there is one, before it is cached; where there is none
// (a page served over plain http from another machine) the Rust side checks it.
// Files read from the cache were checked before they were stored.

const CACHE = "salad-model";
const keyOf = (url, sha) => `${url}?sha256=${sha}`;

async function openCache(use) {
  if (!use || typeof caches === "undefined") return null;
  try { return await caches.open(CACHE); } catch { return null; }
}

// A folder URL, relative to the page or worker (as fetch would resolve it).
function folder(base) {
  try { return new URL(base, globalThis.location ? globalThis.location.href : undefined).href; }
  catch { throw new Error(`the model folder ${base} is not a URL`); }
}

const hex = (buf) => Array.from(new Uint8Array(buf), (b) => b.toString(16).padStart(2, "0")).join("");
const subtle = () => (typeof crypto !== "undefined" && crypto.subtle) || null;

// The manifest from the network (revalidated), or the cached one when the network fails.
export async function fetchManifest(base, useCache) {
  base = folder(base);
  const url = new URL("model.json", base).href;
  let resp;
  try {
    resp = await fetch(url, { cache: "no-cache" });
  } catch (e) {
    const cache = await openCache(useCache);
    const hit = cache && (await cache.match(url));
    if (hit) return new Uint8Array(await hit.arrayBuffer());
    throw new Error(`could not download ${url}: ${e.message}`);
  }
  if (!resp.ok) throw new Error(`could not download ${url}: the server answered ${resp.status}`);
  return new Uint8Array(await resp.arrayBuffer());
}

async function download(url, onChunk) {
  let resp;
  try { resp = await fetch(url); } catch (e) { throw new Error(`could not download ${url}: ${e.message}`); }
  if (!resp.ok) throw new Error(`could not download ${url}: the server answered ${resp.status}`);
  if (!resp.body || !resp.body.getReader) {
    const b = new Uint8Array(await resp.arrayBuffer());
    onChunk(b.length);
    return b;
  }
  const reader = resp.body.getReader();
  const parts = [];
  let n = 0;
  for (;;) {
    let r;
    try { r = await reader.read(); } catch (e) { throw new Error(`the download of ${url} broke off: ${e.message}`); }
    if (r.done) break;
    parts.push(r.value);
    n += r.value.length;
    onChunk(r.value.length);
  }
  const out = new Uint8Array(n);
  let at = 0;
  for (const p of parts) { out.set(p, at); at += p.length; }
  return out;
}

// list: [[name, bytes, sha256], …] from the manifest. Resolves to one
// [Uint8Array, verified, cached] per entry, in order. onProgress (or null) gets
// { phase: "download", file, loaded, total, cached }.
export async function fetchFiles(base, list, useCache, onProgress) {
  base = folder(base);
  const cache = await openCache(useCache);
  const total = list.reduce((s, e) => s + e[1], 0);
  let loaded = 0;
  const tell = (file, cached) => {
    if (onProgress) onProgress({ phase: "download", file, loaded, total, cached });
  };
  return Promise.all(list.map(async ([name, size, sha]) => {
    const url = new URL(name, base).href;
    const hit = cache && (await cache.match(keyOf(url, sha)));
    if (hit) {
      const b = new Uint8Array(await hit.arrayBuffer());
      if (b.length === size) {
        loaded += size;
        tell(name, true);
        return [b, true, true];
      }
    }
    const b = await download(url, (k) => { loaded += k; tell(name, false); });
    if (b.length !== size) throw new Error(`${name} has ${b.length} bytes, the manifest says ${size} (truncated or a different file)`);
    const s = subtle();
    if (!s) return [b, false, false];
    if (hex(await s.digest("SHA-256", b)) !== sha) throw new Error(`${name} is corrupt: its SHA-256 does not match the manifest`);
    return [b, true, false];
  }));
}

// After the model was built from them: store the downloaded files and the
// manifest, then drop what this folder's older bundles left.
export async function storeFiles(base, manifest, list, files) {
  base = folder(base);
  const cache = await openCache(true);
  if (!cache) return;
  const keep = new Set([new URL("model.json", base).href]);
  await cache.put(new URL("model.json", base).href, new Response(manifest));
  for (let i = 0; i < list.length; i++) {
    const [name, , sha] = list[i];
    const key = keyOf(new URL(name, base).href, sha);
    keep.add(key);
    if (!files[i][2]) await cache.put(key, new Response(files[i][0]));
  }
  for (const req of await cache.keys()) {
    if (req.url.startsWith(base) && !keep.has(req.url) && !req.url.slice(base.length).includes("/")) await cache.delete(req);
  }
}

// Forget every cached model file (Generator.clearCache).
export async function clearCache() {
  if (typeof caches === "undefined") return false;
  return caches.delete(CACHE);
}
