"""celldepth.v1 request messages -> engine requests, checked by the rules REST applies too.

Names (method, tta, strategy) go through :func:`celldepth.core.fields.name` (bounded length),
numbers (count, seed, folds, pixel_size_um, tip_diameter_um) through
:func:`celldepth.core.fields.check_range`, the kinds of structured contacts through
:func:`celldepth.core.contacts.parse_kinds` (the reading JSON and CSV contacts get). The engine
checks the rest (image, contact values, whether a name is known). Errors name the proto field
as REST names its field: ``contacts.kind`` with the contact's index (BadRequest field
``contacts[3].kind``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from google.protobuf.message import Message

from celldepth.core import contacts, fields
from celldepth.core.errors import FieldError, InvalidInput, PayloadTooLarge
from celldepth.engine import CompleteRequest, PlanRequest
from celldepth.engine_types import ContactsIn

if TYPE_CHECKING:
    from celldepth.api.grpc._gen import celldepth_pb2

DEFAULT_COUNT = 300
DEFAULT_STRATEGY = "regions"


def optional(msg: Message, name: str) -> float | None:
    """The value of a proto3 ``optional`` double field, None when it is unset."""
    return getattr(msg, name) if msg.HasField(name) else None


def _contacts(msg: celldepth_pb2.CompleteRequest | celldepth_pb2.PlanRequest) -> ContactsIn:
    """Structured contacts (x, y px; height_um µm; kind read as in JSON/CSV) or the text."""
    if len(msg.contacts) > contacts.MAX_CONTACTS:
        reason = f"too many contacts: {len(msg.contacts)} > {contacts.MAX_CONTACTS}"
        raise PayloadTooLarge(f"contacts: {reason}", [FieldError("contacts", reason)])
    if msg.contacts:
        kinds = contacts.parse_kinds([c.kind for c in msg.contacts])
        return [
            contacts.Contact(c.x, c.y, c.height_um, kind)
            for c, kind in zip(msg.contacts, kinds, strict=True)
        ]
    if msg.contacts_text:
        return str(msg.contacts_text)
    reason = "is required (contacts or contacts_text)"
    raise InvalidInput(f"contacts {reason}", [FieldError("contacts", reason)])


def complete_request(msg: celldepth_pb2.CompleteRequest, request_id: str) -> CompleteRequest:
    """A ``celldepth.v1.CompleteRequest`` as the engine's CompleteRequest; InvalidInput if bad."""
    method = fields.name(msg.method, "method")
    tta = fields.name(msg.tta, "tta")
    pixel_size_um = optional(msg, "pixel_size_um")
    if pixel_size_um is not None:
        fields.check_range("pixel_size_um", pixel_size_um)
    folds = int(msg.folds) if msg.HasField("folds") else None
    if folds is not None:
        fields.check_range("folds", folds)
    return CompleteRequest(
        image=bytes(msg.image),
        contacts=_contacts(msg),
        pixel_size_um=pixel_size_um,
        method=method,
        request_id=request_id,
        tta=tta,
        folds=folds,
    )


def plan_request(msg: celldepth_pb2.PlanRequest, request_id: str) -> PlanRequest:
    """A ``celldepth.v1.PlanRequest`` as the engine's PlanRequest (count 0: 300; strategy "":
    regions; contacts: None when both contacts and contacts_text are empty); InvalidInput
    naming ``count``, ``seed``, ``strategy``, ``pixel_size_um``, ``tip_diameter_um`` or
    ``contacts`` if bad."""
    strategy = fields.name(msg.strategy, "strategy") or DEFAULT_STRATEGY
    count = int(msg.count) or DEFAULT_COUNT
    seed = int(msg.seed)
    fields.check_range("count", count)
    fields.check_range("seed", seed)
    pixel_size_um = optional(msg, "pixel_size_um")
    tip = optional(msg, "tip_diameter_um")
    for name, value in (("pixel_size_um", pixel_size_um), ("tip_diameter_um", tip)):
        if value is not None:
            fields.check_range(name, value)
    taken = _contacts(msg) if msg.contacts or msg.contacts_text else None
    return PlanRequest(
        image=bytes(msg.image),
        count=count,
        strategy=strategy,
        seed=seed,
        pixel_size_um=pixel_size_um,
        tip_diameter_um=tip,
        request_id=request_id,
        contacts=taken,
    )
