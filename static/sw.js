// The service worker: the page opens with no network, from what one online visit
// kept. The server fills VERSION (its version and a hash of the static files) and
// FILES (every static file) when it serves this script, so a new release is a new
// worker: it installs at the next online visit, takes over, and drops the old files.

const VERSION = '__CAISSON_WATCH_VERSION__';
const FILES = __CAISSON_WATCH_FILES__;
const STATIC_CACHE = `caisson-watch-static-${VERSION}`;
// Answers of the API, kept across releases; emptied at sign-out (common.js).
const API_CACHE = 'caisson-watch-api';
// Every site's page and report is the same file; the script reads the site from the path.
const PAGES = [
  [/^\/$/, '/static/index.html'],
  [/^\/sites\/[^/]+\/report$/, '/static/report.html'],
  [/^\/sites\/[^/]+$/, '/static/site.html'],
];

self.addEventListener('install', (event) => {
  event.waitUntil((async () => {
    const cache = await caches.open(STATIC_CACHE);
    // `reload`: past the browser's HTTP cache, so the files are this release's.
    await cache.addAll(FILES.map((url) => new Request(url, { cache: 'reload' })));
    await self.skipWaiting();
  })());
});

self.addEventListener('activate', (event) => {
  event.waitUntil((async () => {
    for (const name of await caches.keys()) {
      if (name.startsWith('caisson-watch-static-') && name !== STATIC_CACHE) await caches.delete(name);
    }
    await self.clients.claim();
  })());
});

self.addEventListener('fetch', (event) => {
  const { request } = event;
  const url = new URL(request.url);
  if (request.method !== 'GET' || url.origin !== self.location.origin) return;
  // Who is signed in and how (a CSRF token, the sign-on button) is never kept:
  // a sign-out leaves nothing of it behind.
  if (url.pathname.startsWith('/api/v1/session')) return;
  if (url.pathname.startsWith('/api/')) {
    event.respondWith(networkFirst(request));
    return;
  }
  const page = PAGES.find(([pattern]) => pattern.test(url.pathname));
  const kept = page ? page[1] : url.pathname;
  if (FILES.includes(kept)) event.respondWith(precached(request, kept));
});

/** A static file of this release: from the cache, else the network. */
async function precached(request, path) {
  const cache = await caches.open(STATIC_CACHE);
  return (await cache.match(path, { ignoreVary: true })) ?? fetch(request);
}

/** The API's answer when there is one; else the last one kept for the same URL
 * (any query, for the report of a shift that started since), marked with when it
 * was kept. A 304 or an error is passed on and not kept. */
async function networkFirst(request) {
  const cache = await caches.open(API_CACHE);
  try {
    const response = await fetch(request);
    if (response.status === 200) {
      const headers = new Headers(response.headers);
      headers.set('X-Cached-At', new Date().toISOString());
      const body = await response.clone().blob();
      await cache.put(request, new Response(body, { status: 200, statusText: response.statusText, headers }));
    }
    return response;
  } catch (offline) {
    // By URL alone: the token and the poll's tag vary, what they ask for does not.
    const kept = (await cache.match(request, { ignoreVary: true }))
      ?? (await cache.match(request, { ignoreVary: true, ignoreSearch: true }));
    if (kept) return kept;
    throw offline;
  }
}
