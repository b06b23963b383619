"""A small OpenID provider on loopback for the sign-on tests (helpers/oidc.rs
starts it): discovery, a JWKS, the authorization code flow with PKCE (S256),
ID tokens signed RS256 with joserfc (Authlib's JOSE) with a roles claim when
asked, and admin endpoints that rotate the
signing key and give the next ID tokens another audience.

Run as: python oidc_provider.py CLIENT_ID CLIENT_SECRET
It prints the port it listens on (127.0.0.1), then serves until killed. The
client's redirect URI is registered with `POST /admin/redirect`.
"""

import base64
import hashlib
import html
import json
import secrets
import sys
import threading
import time
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from authlib.oauth2.rfc7636 import create_s256_code_challenge
from joserfc import jwt
from joserfc.jwk import RSAKey

CLIENT_ID, CLIENT_SECRET = sys.argv[1:3]

lock = threading.Lock()
state = {
    "key": None,
    # The `aud` of the ID tokens issued from now on; None: our client's id.
    "audience": None,
    "redirect_uri": None,
    # code -> what it was issued for; each is taken once.
    "codes": {},
}


def rotate():
    kid = secrets.token_hex(8)
    key = RSAKey.generate_key(2048, parameters={"kid": kid, "use": "sig", "alg": "RS256"})
    with lock:
        state["key"] = key
    return kid


rotate()


class Provider(BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass

    @property
    def issuer(self):
        return f"http://127.0.0.1:{self.server.server_address[1]}"

    def answer(self, status, body, content_type="application/json", headers=()):
        data = body.encode() if isinstance(body, str) else json.dumps(body).encode()
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(data)))
        for name, value in headers:
            self.send_header(name, value)
        self.end_headers()
        self.wfile.write(data)

    def form(self):
        length = int(self.headers.get("Content-Length") or 0)
        body = self.rfile.read(length).decode()
        return {k: v[0] for k, v in urllib.parse.parse_qs(body).items()}

    def do_GET(self):
        url = urllib.parse.urlsplit(self.path)
        query = {k: v[0] for k, v in urllib.parse.parse_qs(url.query).items()}
        if url.path == "/.well-known/openid-configuration":
            self.answer(200, {
                "issuer": self.issuer,
                "authorization_endpoint": f"{self.issuer}/authorize",
                "token_endpoint": f"{self.issuer}/token",
                "jwks_uri": f"{self.issuer}/jwks",
                "response_types_supported": ["code"],
                "subject_types_supported": ["public"],
                "id_token_signing_alg_values_supported": ["RS256"],
                "code_challenge_methods_supported": ["S256"],
                "scopes_supported": ["openid", "email", "profile"],
                "token_endpoint_auth_methods_supported": [
                    "client_secret_basic", "client_secret_post"],
            })
        elif url.path == "/jwks":
            with lock:
                public = state["key"].as_dict(private=False)
            self.answer(200, {"keys": [public]})
        elif url.path == "/authorize":
            refusal = self.check_authorize(query)
            if refusal:
                return self.answer(400, refusal, "text/plain")
            # The person types who they are (no password: a test provider).
            page = (
                "<!doctype html><title>Test provider</title>"
                f"<form method=post action='/authorize?{html.escape(url.query)}'>"
                "<label>Subject <input name=subject></label>"
                "<label>Email <input name=email></label>"
                "<button type=submit id=approve>Sign in</button></form>"
            )
            self.answer(200, page, "text/html")
        else:
            self.answer(404, {"error": "not_found"})

    def check_authorize(self, query):
        if query.get("client_id") != CLIENT_ID:
            return "unknown client_id"
        if query.get("redirect_uri") != state["redirect_uri"]:
            return f"redirect_uri {query.get('redirect_uri')} is not registered"
        if query.get("response_type") != "code":
            return "only response_type=code"
        if query.get("code_challenge_method") != "S256" or not query.get("code_challenge"):
            return "PKCE with S256 is required"
        if "openid" not in query.get("scope", "").split():
            return "the openid scope is required"
        return None

    def do_POST(self):
        url = urllib.parse.urlsplit(self.path)
        if url.path == "/authorize":
            query = {k: v[0] for k, v in urllib.parse.parse_qs(url.query).items()}
            refusal = self.check_authorize(query)
            if refusal:
                return self.answer(400, refusal, "text/plain")
            form = self.form()
            code = secrets.token_urlsafe(24)
            with lock:
                state["codes"][code] = {
                    "subject": form["subject"],
                    "email": form.get("email") or None,
                    # JSON: what the `caisson_roles` claim says of them.
                    "roles": json.loads(form["roles"]) if form.get("roles") else None,
                    "nonce": query.get("nonce"),
                    "challenge": query["code_challenge"],
                    "redirect_uri": query["redirect_uri"],
                }
            back = urllib.parse.urlencode({"code": code, "state": query.get("state", "")})
            self.answer(302, "", "text/plain", [("Location", f"{query['redirect_uri']}?{back}")])
        elif url.path == "/token":
            self.token()
        elif url.path == "/admin/rotate":
            self.answer(200, {"kid": rotate()})
        elif url.path in ("/admin/audience", "/admin/redirect"):
            length = int(self.headers.get("Content-Length") or 0)
            name = url.path.removeprefix("/admin/").replace("redirect", "redirect_uri")
            with lock:
                state[name] = json.loads(self.rfile.read(length))[name]
            self.answer(200, {})
        else:
            self.answer(404, {"error": "not_found"})

    def client_authenticated(self, form):
        sent = (form.get("client_id"), form.get("client_secret"))
        basic = self.headers.get("Authorization", "")
        if basic.startswith("Basic "):
            pair = base64.b64decode(basic[6:]).decode()
            user, _, password = pair.partition(":")
            sent = (urllib.parse.unquote_plus(user), urllib.parse.unquote_plus(password))
        return sent == (CLIENT_ID, CLIENT_SECRET)

    def token(self):
        form = self.form()
        if not self.client_authenticated(form):
            return self.answer(401, {"error": "invalid_client"})
        with lock:
            issued = state["codes"].pop(form.get("code", ""), None)
            key, audience = state["key"], state["audience"] or CLIENT_ID
        if (
            form.get("grant_type") != "authorization_code"
            or issued is None
            or form.get("redirect_uri") != issued["redirect_uri"]
        ):
            return self.answer(400, {"error": "invalid_grant",
                                     "error_description": "unknown, used or mismatched code"})
        if create_s256_code_challenge(form.get("code_verifier", "")) != issued["challenge"]:
            return self.answer(400, {"error": "invalid_grant",
                                     "error_description": "the PKCE verifier does not match"})
        now = int(time.time())
        claims = {
            "iss": self.issuer,
            "sub": issued["subject"],
            "aud": audience,
            "iat": now,
            "exp": now + 300,
            "nonce": issued["nonce"],
        }
        if issued["email"]:
            claims.update({"email": issued["email"], "email_verified": True})
        if issued["roles"] is not None:
            claims["caisson_roles"] = issued["roles"]
        id_token = jwt.encode({"alg": "RS256", "kid": key.kid}, claims, key)
        self.answer(200, {
            "access_token": secrets.token_urlsafe(24),
            "token_type": "Bearer",
            "expires_in": 300,
            "id_token": id_token,
        })


server = ThreadingHTTPServer(("127.0.0.1", 0), Provider)
print(server.server_address[1], flush=True)
server.serve_forever()
