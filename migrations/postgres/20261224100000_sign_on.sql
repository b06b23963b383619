-- Issue 32, single sign-on: a user's subject at an OpenID provider, unique per
-- issuer (both NULL: no sign-on).
ALTER TABLE users ADD COLUMN oidc_issuer TEXT COLLATE "C";
ALTER TABLE users ADD COLUMN oidc_subject TEXT COLLATE "C";
CREATE UNIQUE INDEX users_by_oidc ON users (oidc_issuer, oidc_subject);
