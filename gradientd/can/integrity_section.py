"""The `can.integrity` section: the car's counter/checksum scheme and per-message entries.

`parse_integrity` reads the section (legacy modes are refused with the fix);
`protection` decides, for one mapped message, what is checked (a `ProtectionSpec` built
against the DBC's layout) or why nothing is (declared unprotected, or nothing in the DBC).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gradientd.can.dbc import DbcFile
from gradientd.can.field_names import candidates, why
from gradientd.can.integrity import (
    SCHEME_OPTIONS,
    SCHEMES,
    Protection,
    ProtectionSpec,
    SchemeError,
    detect_fields,
)
from gradientd.can.mapping import UNPROTECTED
from gradientd.validate import ConfigError, Section
from gradientd.validate import close_hint as _close

_SCHEME_LIST = ", ".join(sorted(SCHEMES))
_INTEGRITY_FIX = (
    "name the car's counter/checksum scheme, e.g. can.integrity: {scheme: gradientd} "
    f"(one of {_SCHEME_LIST}), and declare a message that cannot be checked under "
    "can.integrity.messages as MESSAGE: unprotected"
)


@dataclass(frozen=True)
class IntegrityConfig:
    """`can.integrity` as written: the car's scheme and per-message entries."""

    can: Section  # the can: section (for errors on the short form)
    scheme: str | None
    section: Section | None  # can.integrity, when a mapping
    messages: Section | None  # can.integrity.messages

    def error(self, text: str) -> ConfigError:
        if self.section is not None:
            return self.section.error("scheme" if "scheme" in self.section else "messages", text)
        return self.can.error("integrity", text)


def _scheme_name(sec: Section, key: str, value: Any) -> str:
    if not isinstance(value, str) or value not in SCHEMES:
        shown = value if isinstance(value, str) else repr(value)
        raise sec.error(
            key,
            f"unknown scheme {shown!r}{_close(str(value), SCHEMES)} (known: "
            f"{_SCHEME_LIST}, or {UNPROTECTED})",
        )
    return value


def parse_integrity(sec: Section, dbc: DbcFile) -> IntegrityConfig:
    """Parse `can.integrity`; legacy modes (auto, strict, off) are refused with the fix."""
    if "integrity" not in sec:
        sec.mark_used("integrity")
        return IntegrityConfig(sec, None, None, None)
    raw = sec.raw("integrity")
    if raw is False or raw in ("off", "auto", "strict"):
        word = "off" if raw is False else raw
        why = {
            "auto": "a message whose DBC has a counter or checksum is now always checked from "
            "the first frame, so the bus cannot switch the check off",
            "strict": "checking from the first frame is now the only behaviour; what is "
            "needed is how the car computes its checksums",
            "off": "switching every check off is gone; only a message declared unprotected "
            "is used unchecked",
        }[word]
        raise sec.error("integrity", f"{word} is no longer accepted: {why}; {_INTEGRITY_FIX}")
    if isinstance(raw, str):
        return IntegrityConfig(sec, _scheme_name(sec, "integrity", raw), None, None)
    if not isinstance(raw, dict):
        raise sec.error("integrity", f"expected a scheme name or a mapping; {_INTEGRITY_FIX}")
    sub = sec.section("integrity")
    scheme = _scheme_name(sub, "scheme", sub.raw("scheme")) if "scheme" in sub else None
    sub.mark_used("scheme")
    messages = sub.optional_section("messages")
    names = [m.name for m in dbc.db.messages]
    if messages is not None:
        for key in tuple(messages.keys()):
            if key in dbc.skipped:
                continue  # unusable: a config that maps it is refused naming why
            if key not in names:
                raise messages.error(
                    key, f"message {key!r} is not in the DBC{_close(str(key), names)}"
                )
    sub.finish()
    return IntegrityConfig(sec, scheme, sub, messages)


def _signal_list(sec: Section, key: str, message: Any) -> tuple[str, ...] | None:
    """counter:/checksum: as written: None if absent, () for `none`, else signal names."""
    if key not in sec:
        sec.mark_used(key)
        return None
    if sec.raw(key) == "none":
        return ()
    names = sec.strings(key)
    known = [s.name for s in message.signals]
    for n in names:
        if n not in known:
            raise sec.error(key, f"signal {n!r} is not in message {message.name}{_close(n, known)}")
    return names


def _options(sub: Section, scheme: str | None) -> dict[str, Any]:
    options: dict[str, Any] = {}
    for opt in sorted(SCHEME_OPTIONS.get(scheme or "", frozenset())):
        if opt not in sub:
            sub.mark_used(opt)
        elif opt in ("data_ids", "exclude_bytes"):
            value = sub.raw(opt)
            value = [value] if isinstance(value, int) else value
            if not isinstance(value, list) or not all(
                isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 0xFF for v in value
            ):
                raise sub.error(opt, "expected a list of integers 0-255 (or one integer)")
            options[opt] = tuple(value)
        else:
            options[opt] = sub.integer(opt, ge=0, le=0xFFFF)
    return options


_NONE_IN_DBC = "no counter or checksum in the DBC"


def protection(
    cfg: IntegrityConfig, message: Any, mapped_at: ConfigError
) -> tuple[ProtectionSpec | None, str, str]:
    """How one mapped message is checked: (spec, "", why) or (None, "config" | "dbc", why).

    "config": declared unprotected while the DBC has a counter or checksum (its checks are
    off); "dbc": the DBC has neither (where a scheme is declared, the config must say so).
    `why`: each field and the name convention that found it, or why nothing is checked.
    `mapped_at` is an error located at the signals.*.message key that maps the message
    (where to point when the config says nothing about the message itself).
    """
    key = message.name
    msgs = cfg.messages
    entry = msgs.raw(key) if msgs is not None and key in msgs else None
    if entry == UNPROTECTED:
        try:
            has_fields = any(detect_fields(message))
        except SchemeError:
            has_fields = True
        if has_fields:
            return None, "config", "declared unprotected in the config"
        return None, "dbc", f"{_NONE_IN_DBC}; declared unprotected in the config"
    scheme = cfg.scheme
    sub: Section | None = None

    def fail(text: str) -> ConfigError:
        if sub is not None:
            return sub.error("scheme" if "scheme" in sub else next(iter(sub.keys())), text)
        if entry is not None and msgs is not None:
            return msgs.error(key, text)
        if cfg.scheme is not None:
            return cfg.error(text)
        return ConfigError(text, file=mapped_at.file, line=mapped_at.line, key=mapped_at.key)

    if isinstance(entry, str):
        assert msgs is not None  # entry was read from msgs
        scheme = _scheme_name(msgs, key, entry)
    elif entry is not None:
        assert msgs is not None
        if not isinstance(entry, dict):
            raise msgs.error(key, f"expected a scheme name, {UNPROTECTED}, or a mapping")
        sub = msgs.section(key)
        if "scheme" in sub:
            scheme = _scheme_name(sub, "scheme", sub.raw("scheme"))
    detect_error = ""
    counter: tuple[str, ...] | None
    checksum: tuple[str, ...] | None
    try:
        counter, checksum = detect_fields(message)
    except SchemeError as exc:
        counter = checksum = None
        detect_error = str(exc)
    modulus, step, options = None, 1, {}
    named: set[str] = set()  # the fields the config names itself
    if sub is not None:
        given = _signal_list(sub, "counter", message)
        counter = given if given is not None else counter
        named |= {"counter"} if given is not None else set()
        given = _signal_list(sub, "checksum", message)
        checksum = given if given is not None else checksum
        named |= {"checksum"} if given is not None else set()
        modulus = (
            sub.integer("counter_modulus", None, ge=2, le=1 << 16)
            if ("counter_modulus" in sub)
            else None
        )
        sub.mark_used("counter_modulus")
        step = sub.integer("counter_step", 1, ge=1, le=1 << 15)
        options = _options(sub, scheme)
        sub.finish()
    if counter is None or checksum is None:
        raise fail(detect_error)
    if not counter and not checksum:
        if named == {"counter", "checksum"}:
            return None, "config", "the config names no counter and no checksum"
        if scheme is not None:
            # a scheme is declared for it: a message it cannot check is never used silently
            raise fail(_nothing_found(message, scheme, cfg.scheme is None or entry is not None))
        return None, "dbc", f"{_NONE_IN_DBC}, and no scheme declared"
    if checksum and scheme is None:
        fields = ", ".join(checksum + counter)
        raise fail(
            f"message {key} has a checksum ({fields}) but no scheme says how it is computed: "
            f"set can.integrity.scheme for the car, or can.integrity.messages.{key}: SCHEME "
            f"(one of {_SCHEME_LIST}), or {key}: {UNPROTECTED} to use it unchecked"
        )
    spec = ProtectionSpec(scheme if checksum else None, counter, checksum, modulus, step, options)
    try:
        Protection(spec, message)  # built once here: the scheme checks the DBC's layout
    except SchemeError as exc:
        raise fail(f"message {key}: {exc}") from None
    return spec, "", _reason(message, counter, checksum, named, scheme)


def _nothing_found(message: Any, scheme: str, own: bool) -> str:
    key = message.name
    where = f"can.integrity.messages.{key}" if own else "can.integrity.scheme"
    found = candidates(message)
    hint = f"candidates: {'; '.join(found)}" if found else "no signal of it looks like one"
    return (
        f"message {key}: {where} declares scheme {scheme}, but no signal of {key} is a counter "
        f"or checksum by any name gradientd knows ({hint}): name them, "
        f"can.integrity.messages.{key}: {{checksum: SIGNAL, counter: SIGNAL}}, or declare "
        f"{key}: {UNPROTECTED} to use it unchecked"
    )


def _reason(
    message: Any,
    counter: tuple[str, ...],
    checksum: tuple[str, ...],
    named: set[str],
    scheme: str | None,
) -> str:
    """What protects the message and why each field is the one (for check-config)."""
    parts = []
    for role, fields in (("checksum", checksum), ("counter", counter)):
        if fields:
            how = "named in the config" if role in named else why(message, fields[0])
            parts.append(f"{role} {'+'.join(fields)}: {how}")
        elif role in named:
            parts.append(f"no {role} (the config says none)")
        else:
            parts.append(f"no {role} signal in the DBC")
    if not checksum and scheme is not None:
        found = candidates(message, counter)
        parts.append(
            f"only the counter is checked, not scheme {scheme}"
            + (f" (checksum candidates: {'; '.join(found)})" if found else "")
        )
    return "; ".join(parts)
