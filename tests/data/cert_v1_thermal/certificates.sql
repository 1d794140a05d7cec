PRAGMA user_version = 1;
BEGIN TRANSACTION;
CREATE TABLE issued (
    number TEXT PRIMARY KEY REFERENCES numbers(number),
    content_sha256 TEXT NOT NULL,
    issued_at TEXT NOT NULL
, pdf_sha256 TEXT);
INSERT INTO "issued" VALUES('TCL-000001','c6c3ae340e98ba0bbf5e69d0785cea4a511bb022364813df65419d37be520b1f','2026-12-16T10:29:26+00:00','cb51e2e51b21fa48c3e1197a6cdb26d7915109e157d24ee78a9f368aa157c066');
CREATE TABLE numbers (
    lab TEXT NOT NULL,
    seq INTEGER NOT NULL,
    number TEXT NOT NULL UNIQUE,
    session TEXT NOT NULL,
    fit_revision INTEGER NOT NULL,
    reserved_at TEXT NOT NULL,
    PRIMARY KEY (lab, seq)
);
INSERT INTO "numbers" VALUES('TCL',1,'TCL-000001','10699369d599494d997faad85d2e3908',1,'2026-12-16T10:29:24+00:00');
CREATE TRIGGER numbers_no_update BEFORE UPDATE ON numbers
BEGIN SELECT RAISE(ABORT, 'certificate numbers are never changed'); END;
CREATE TRIGGER numbers_no_delete BEFORE DELETE ON numbers
BEGIN SELECT RAISE(ABORT, 'certificate numbers are never deleted'); END;
CREATE TRIGGER issued_no_update BEFORE UPDATE ON issued
BEGIN SELECT RAISE(ABORT, 'issued certificates are never changed'); END;
CREATE TRIGGER issued_no_delete BEFORE DELETE ON issued
BEGIN SELECT RAISE(ABORT, 'issued certificates are never deleted'); END;
COMMIT;
