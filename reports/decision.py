"""The certificate's decision rule: a thin re-export of calibration.acceptance.

The rule (its names, stated texts, U combination, findings and verdict) lives in
calibration.acceptance so the run (procedures.analysis), the stored fit and the
certificate apply the same one; this module keeps the certificate-side names.
"""

from __future__ import annotations

from calibration.acceptance import (
    ANGLES,
    DEFAULT_RULE,
    QUANTITIES,
    RULE_NAMES,
    RULE_TEXTS,
    RULES,
    SPEC_KEYS,
    UNITS,
    Decision,
    Finding,
    decide,
    expanded_uncertainty,
    findings,
    reasons,
    row,
)

#: the default rule's name and text (what a certificate states unless the bench says else).
RULE_NAME = RULE_NAMES[DEFAULT_RULE]
RULE_TEXT = RULE_TEXTS[DEFAULT_RULE]

__all__ = ["ANGLES", "DEFAULT_RULE", "QUANTITIES", "RULES", "RULE_NAME", "RULE_NAMES",
           "RULE_TEXT", "RULE_TEXTS", "SPEC_KEYS", "UNITS", "Decision", "Finding", "decide",
           "expanded_uncertainty", "findings", "reasons", "row"]
