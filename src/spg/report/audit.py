"""The audit status that every report made from the records ends with (docs/RECORDS.md).

A report printed and kept on paper carries the head of the records' audit chain (its newest
entry's index and hash): ``spg audit verify --head INDEX:HASH`` later proves that nothing the
report rests on was removed or altered since.  A hash is only worth keeping if the chain was
verified when the report was made, so the status says which of three it is:

``verified``
    :meth:`~spg.store.RecordStore.verify` passed just now: the head is printed, with the
    command that checks it later.
``broken``
    The chain does not verify: the report says so, with the reason, and prints **no** head
    hash (a hash read from a chain that does not verify vouches for nothing).
``not verified``
    The report was made without checking its records (e.g. from records handed to a report
    function without their store): it says so, and prints no head either.

One status is made per report (:func:`audit_status`) and written by the same functions into
every format: :func:`add_audit_section` (text, and so the PDFs, which are the text's pages),
:func:`audit_html`, :func:`audit_json` and the one-line :func:`audit_line` of the commands'
summaries.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import html
from typing import TYPE_CHECKING, Any

from spg.report._text import Text, when

if TYPE_CHECKING:
    from spg.store import AuditReport, RecordStore

__all__ = [
    "AuditState",
    "AuditStatus",
    "add_audit_section",
    "audit_fields",
    "audit_html",
    "audit_json",
    "audit_line",
    "audit_status",
]


class AuditState(enum.Enum):
    """Whether the records a report was made from were verified, and how it came out."""

    VERIFIED = "verified"
    BROKEN = "broken"
    NOT_VERIFIED = "not verified"


@dataclasses.dataclass(frozen=True)
class AuditStatus:
    """The audit chain's state when a report was made.

    Attributes
    ----------
    state : AuditState
    records : str
        The records database (its path or URL, without a password).
    entries : int
        Audit entries read (0 when not verified).
    head_index, head_hash : int or None, str or None
        The chain's head; set only when ``state`` is ``VERIFIED``.
    anchored_index : int or None
        The newest entry the anchor file vouches for (``VERIFIED`` only).
    reason : str or None
        ``BROKEN``: what is wrong; ``NOT_VERIFIED``: why it was not checked.
    first_bad_index : int or None
        ``BROKEN``: the first entry that fails, when the fault is one entry's.
    checked_at : datetime or None
        When the verification ran (UTC); ``None`` when it did not.
    notes : tuple of str
        Checks the verification could not make on this database (PostgreSQL: no file check).
    """

    state: AuditState
    records: str
    entries: int = 0
    head_index: int | None = None
    head_hash: str | None = None
    anchored_index: int | None = None
    reason: str | None = None
    first_bad_index: int | None = None
    checked_at: dt.datetime | None = None
    notes: tuple[str, ...] = ()

    @classmethod
    def from_report(
        cls, report: AuditReport, records: str, checked_at: dt.datetime | None = None
    ) -> AuditStatus:
        """The status of a verification's ``report`` (:meth:`RecordStore.verify`)."""
        at = checked_at or dt.datetime.now(dt.UTC)
        if report.ok:
            return cls(
                AuditState.VERIFIED,
                records,
                report.entries,
                report.head_index,
                report.head_hash,
                report.anchored_index,
                checked_at=at,
                notes=tuple(report.notes),
            )
        return cls(
            AuditState.BROKEN,
            records,
            report.entries,
            reason=report.reason or "the audit chain does not verify",
            first_bad_index=report.first_bad_index,
            checked_at=at,
            notes=tuple(report.notes),
        )

    @classmethod
    def not_verified(cls, why: str, records: str = "not named") -> AuditStatus:
        """A report made without verifying its records, and ``why``."""
        return cls(AuditState.NOT_VERIFIED, records, reason=why)

    @property
    def verified(self) -> bool:
        """True only when the chain was verified and passed."""
        return self.state is AuditState.VERIFIED


#: What a report made from records without their store says (the report functions' default).
UNCHECKED = AuditStatus.not_verified("the report was made from records without their store")


def audit_status(store: RecordStore) -> AuditStatus:
    """Verify ``store``'s records now and return the status a report prints.

    Verification reads the whole chain and the rows it covers (a fraction of a second for a
    treatment's records; longer for a year of them).  It never raises for a broken or corrupt
    database: that is the ``BROKEN`` status.
    """
    return AuditStatus.from_report(store.verify(), str(store.source))


def _problem(status: AuditStatus) -> str:
    return f"BROKEN: {status.reason}"  # the reason names the entry, table and row


def audit_fields(status: AuditStatus) -> list[tuple[str, str]]:
    """``(label, value)`` pairs of the status, as every format shows them."""
    if status.state is AuditState.VERIFIED:
        index = status.anchored_index
        anchored = "" if index is None else f", anchored to entry {index}"
        checked = "" if status.checked_at is None else f" at {when(status.checked_at)}"
        return [
            ("records", status.records),
            ("audit", f"verified{checked}: {status.entries} entries, chain intact{anchored}"),
            ("head entry", "-" if status.head_index is None else str(status.head_index)),
            ("head hash", status.head_hash or "- (an empty chain)"),
        ]
    if status.state is AuditState.BROKEN:
        checked = "" if status.checked_at is None else f" (checked {when(status.checked_at)})"
        return [
            ("records", status.records),
            ("audit", _problem(status) + checked),
            ("head hash", "none to keep: the audit chain does not verify"),
        ]
    return [
        ("records", status.records),
        ("audit", f"NOT VERIFIED: {status.reason}"),
        ("head hash", "none to keep: the records were not verified"),
    ]


def _advice(status: AuditStatus) -> list[str]:
    if status.state is AuditState.VERIFIED:
        if status.head_hash is None:
            return ["The audit chain was empty when this report was made."]
        # The command on a line of its own: a printed page (100 characters) does not break it.
        return [
            "Keep this page: this command proves that nothing was removed or altered since:",
            f"  spg audit verify --head {status.head_index}:{status.head_hash}",
        ]
    if status.state is AuditState.BROKEN:
        return [
            "THESE RECORDS CANNOT BE TRUSTED: the report may not show what happened. Keep the "
            "database as it is and have a physicist run `spg audit verify`."
        ]
    return ["Run `spg audit verify` on the records before relying on this report."]


def add_audit_section(t: Text, status: AuditStatus) -> None:
    """The report's closing "Audit" section (text, and so the PDF pages)."""
    t.section("Audit")
    t.fields(audit_fields(status))
    for note in status.notes:
        t.line(f"note: {note}")
    for line in _advice(status):
        t.line(line)


def audit_line(status: AuditStatus) -> str:
    """The status in one line, for a command's summary."""
    if status.state is AuditState.VERIFIED:
        return (
            f"records {status.records}: audit verified, {status.entries} entries, head entry "
            f"{status.head_index} hash {status.head_hash or '-'}"
        )
    if status.state is AuditState.BROKEN:
        return f"records {status.records}: audit {_problem(status)} (no head hash to keep)"
    return f"records {status.records}: audit NOT VERIFIED: {status.reason}"


def audit_json(status: AuditStatus) -> dict[str, Any]:
    """The status as a JSON object (``head_hash`` is ``null`` unless verified)."""
    return {
        "status": status.state.value,
        "verified": status.verified,
        "records": status.records,
        "entries": status.entries,
        "head_index": status.head_index,
        "head_hash": status.head_hash,
        "anchored_index": status.anchored_index,
        "reason": status.reason,
        "first_bad_index": status.first_bad_index,
        "checked_at": None if status.checked_at is None else status.checked_at.isoformat(),
        "notes": list(status.notes),
    }


def audit_html(status: AuditStatus) -> str:
    """The "Audit" section as escaped HTML (a ``<section class="audit">``)."""
    e = html.escape
    styles = {
        "audit": f"color:{'#0a6a0a' if status.verified else '#b00000'};font-weight:bold",
        "head hash": "font-family:monospace;word-break:break-all",
    }
    rows = "\n".join(
        f"  <dt>{e(k)}</dt><dd" + (f' style="{styles[k]}"' if k in styles else "") + f">{e(v)}</dd>"
        for k, v in audit_fields(status)
    )
    notes = "".join(f"<p>note: {e(n)}</p>" for n in status.notes)
    advice = "<br>".join(e(line.strip()) for line in _advice(status))
    return (
        f'<section class="audit" data-audit="{e(status.state.value)}">\n<h2>Audit</h2>\n'
        f"<dl>\n{rows}\n</dl>\n{notes}<p>{advice}</p>\n</section>"
    )
