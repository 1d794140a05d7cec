PRAGMA user_version = 1;
BEGIN TRANSACTION;
CREATE TABLE issued (
    number TEXT PRIMARY KEY REFERENCES numbers(number),
    content_sha256 TEXT NOT NULL,
    issued_at TEXT NOT NULL
, pdf_sha256 TEXT);
INSERT INTO "issued" VALUES('TCL-000001','7558a88da2d90f2a3c0f4ba732f7479f81e7dc7e78e12ef0f7219cb2937c2ec6','2026-12-16T09:58:06+00:00','801276ba80a239e50371a25eb705ee5cfd68798b0a0b916135e246ad3ab31297');
CREATE TABLE numbers (
    lab TEXT NOT NULL,
    seq INTEGER NOT NULL,
    number TEXT NOT NULL UNIQUE,
    session TEXT NOT NULL,
    fit_revision INTEGER NOT NULL,
    reserved_at TEXT NOT NULL,
    PRIMARY KEY (lab, seq)
);
INSERT INTO "numbers" VALUES('TCL',1,'TCL-000001','230b384d17d74943bdb2098c67b73dac',1,'2026-12-16T09:58:05+00:00');
CREATE TRIGGER numbers_no_update BEFORE UPDATE ON numbers
BEGIN SELECT RAISE(ABORT, 'certificate numbers are never changed'); END;
CREATE TRIGGER numbers_no_delete BEFORE DELETE ON numbers
BEGIN SELECT RAISE(ABORT, 'certificate numbers are never deleted'); END;
CREATE TRIGGER issued_no_update BEFORE UPDATE ON issued
BEGIN SELECT RAISE(ABORT, 'issued certificates are never changed'); END;
CREATE TRIGGER issued_no_delete BEFORE DELETE ON issued
BEGIN SELECT RAISE(ABORT, 'issued certificates are never deleted'); END;
COMMIT;
