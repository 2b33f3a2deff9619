// The page's service worker: keeps the page and the wasm module, so a second
// visit starts from disk and works with the server gone. The list of files and
// their version are in shell.js, written by scripts/build-web.sh: a new build is
// a new version, installed beside the old one and switched to on the next visit.
// The model's files are not handled here: the package's loader keeps them in
// the Cache API under their checksums (crate/js/bundle-loader.js).
importScripts("shell.js");
const CACHE = "salad-shell-" + self.SHELL.version;
const scope = new URL("./", self.location.href).href;
const files = new Set(self.SHELL.files.map((f) => new URL(f, scope).href));

self.addEventListener("install", (ev) => {
  ev.waitUntil(caches.open(CACHE).then((c) => c.addAll([...files])).then(() => self.skipWaiting()));
});

self.addEventListener("activate", (ev) => {
  ev.waitUntil((async () => {
    for (const k of await caches.keys()) if (k.startsWith("salad-shell-") && k !== CACHE) await caches.delete(k);
    await self.clients.claim();
  })());
});

self.addEventListener("fetch", (ev) => {
  const req = ev.request;
  if (req.method !== "GET") return;
  const url = new URL(req.url);
  // The page itself, with or without its settings in the query.
  const key = req.mode === "navigate" && url.href.startsWith(scope) ? scope : url.href;
  if (!files.has(key)) return;
  ev.respondWith((async () => {
    const hit = await caches.match(key, { cacheName: CACHE });
    return hit || fetch(req);
  })());
});
