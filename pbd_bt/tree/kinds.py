"""Node kinds as registered entries (like BehaviorTree.CPP's factory): one class per kind.

A :class:`NodeKind` carries everything pbd-bt does with one kind of tree node: its YAML keys and
reading, its checks, its YAML dump, its py_trees build, its BT.CPP XML element (export and
import) and its one-line label for ``pbd-bt show``. The YAML reader, the validator, the builder,
the XML reader/writer and ``show`` look a node's kind up here and never branch on node types.

The node itself is a frozen dataclass (see :mod:`pbd_bt.tree.spec` for the shape every kind
follows: ``name``, ``provenance``, a ``kind`` ClassVar, and ``children`` for list kinds or
``child`` for one-child kinds). Most kinds only declare data::

    @dataclass(frozen=True)
    class Repeat:
        name: str
        child: Any
        num_cycles: int = 1
        provenance: Any = None
        kind: ClassVar[str] = "repeat"

    @register_kind
    class RepeatKind(NodeKind):
        key = "repeat"                       # YAML kind key
        node_type = Repeat
        shape = Shape.DECORATOR              # one child (COMPOSITE: a list, LEAF: none)
        options = (Option("num_cycles", int, required=True, minimum=1, maximum=1_000_000),)
        xml_tag = "Repeat"                   # the BT.CPP element written and read

        def build(self, node, children, ctx):
            return py_trees.decorators.Repeat(node.name, child=children[0],
                                              num_success=node.num_cycles)

Plugins register kinds through the entry-point group ``pbd_bt.node_kinds`` (a module whose import
runs ``@register_kind``, or a NodeKind subclass)::

    [project.entry-points."pbd_bt.node_kinds"]
    loops = "my_pkg.loops"

The built-in kinds live in :mod:`pbd_bt.tree.builtin_kinds`, loaded the same way (first).
"""

from __future__ import annotations

import enum
import importlib
import inspect
import math
from dataclasses import dataclass, replace
from importlib import metadata
from typing import Any, Callable, ClassVar, Iterable, Iterator, TypeVar

from pbd_bt.errors import PbdBtError
from pbd_bt.plugins import LoadsPluginsOnce

ENTRY_POINT_GROUP = "pbd_bt.node_kinds"
BUILTIN_MODULE = "pbd_bt.tree.builtin_kinds"

K = TypeVar("K", bound=type)


class KindRegistrationError(PbdBtError):
    """A kind key or XML tag registered twice, or a class that is not a NodeKind."""


class Shape(enum.Enum):
    """How a kind holds children: COMPOSITE (``children``, a YAML list), DECORATOR (``child``,
    one YAML mapping) or LEAF (none; the kind key holds a scalar)."""

    COMPOSITE = "composite"
    DECORATOR = "decorator"
    LEAF = "leaf"


def _finite(value: Any) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


@dataclass(frozen=True)
class Option:
    """One scalar parameter of a kind: the YAML key and dataclass field ``key``.

    ``type`` is ``int``, ``float`` or ``str``; ``minimum``/``maximum`` bound numbers (inclusive),
    ``choices`` strings. ``xml`` is the BT.CPP attribute (default ``key``); ``to_text`` /
    ``from_text`` convert for XML (default: ``str`` / the type). ``check`` replaces the default
    check: it returns a problem text or None.
    """

    key: str
    type: type
    required: bool = False
    default: Any = None
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    xml: str | None = None
    to_text: Callable[[Any], str] | None = None
    from_text: Callable[[str], Any] | None = None
    check: Callable[[Any], str | None] | None = None

    @property
    def xml_name(self) -> str:
        return self.xml or self.key

    def problem(self, value: Any) -> str | None:
        """What is wrong with ``value`` (None if it is fine)."""
        if self.check is not None:
            return self.check(value)
        if self.type is int:
            if not isinstance(value, int) or isinstance(value, bool):
                return f"must be an integer, got {value!r}"
        elif self.type is float:
            if not _finite(value):
                return f"must be a finite number, got {value!r}"
        elif self.type is str:
            if not isinstance(value, str):
                return f"must be a string, got {value!r}"
            if self.choices and value not in self.choices:
                return f"must be one of {', '.join(self.choices)}, got {value!r}"
            return None
        if self.minimum is not None and value < self.minimum:
            return f"must be >= {self.minimum:g}, got {value!r}"
        if self.maximum is not None and value > self.maximum:
            return f"must be <= {self.maximum:g}, got {value!r}"
        return None

    def encode(self, value: Any) -> str:
        if self.to_text is not None:
            return self.to_text(value)
        return repr(float(value)) if self.type is float else str(value)

    def decode(self, text: str) -> Any:
        """Read the XML text; ValueError if it cannot be read."""
        if self.from_text is not None:
            return self.from_text(text)
        if self.type is int:
            return int(text.strip())
        if self.type is float:
            return float(text.strip())
        return text

    def normalise(self, value: Any) -> Any:
        if self.type is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        return value


class NodeKind:
    """One kind of tree node. Subclass, set the ClassVars, implement :meth:`build`, and decorate
    with :func:`register_kind`. The defaults handle composites and decorators with scalar
    ``options`` completely; leaf kinds (skills, subtree references) override the hooks.

    The helper objects passed in (``reader``, ``dumper``, ``checker``, ``ctx``, ``writer``) are
    documented on the methods that take them; kinds use only what is listed there.
    """

    #: The YAML kind key (``retry``); unique.
    key: ClassVar[str] = ""
    #: The frozen dataclass of this kind's nodes.
    node_type: ClassVar[type] = object
    #: How the node holds children.
    shape: ClassVar[Shape] = Shape.LEAF
    #: Scalar parameters (YAML keys, dataclass fields, BT.CPP attributes).
    options: ClassVar[tuple[Option, ...]] = ()
    #: The BT.CPP element written for this kind (None: the kind writes no element of its own).
    xml_tag: ClassVar[str | None] = None
    #: Further BT.CPP elements read as this kind.
    xml_aliases: ClassVar[tuple[str, ...]] = ()
    #: BT.CPP's node type for the element: Action, Condition, Control, Decorator or SubTree.
    btcpp_type: ClassVar[str] = ""
    #: One line for ``pbd-bt kinds`` and the docs.
    summary: ClassVar[str] = ""

    # ---- YAML -----------------------------------------------------------------------------------
    def yaml_keys(self) -> tuple[str, ...]:
        """Keys a node of this kind may have, in dump order (children last)."""
        return ("name", *(o.key for o in self.options), "provenance", self.key)

    def read_yaml(self, reader: Any, entries: dict[str, Any], path: str, depth: int, name: Any,
                  provenance: Any) -> Any:
        """A node from a YAML mapping (``entries``: key -> (line, value)); None if unreadable.

        ``reader`` offers ``read_children(payload, path, key, depth)``, ``read_child(...)``,
        ``option(entries, option)``, ``opt_scalar(entries, key)``, ``scalar_dict(...)`` and
        ``problems`` (a :class:`~pbd_bt.tree.problems.ProblemLog`).
        """
        payload = entries[self.key][1]
        if self.shape is Shape.COMPOSITE:
            body = reader.read_children(payload, path, self.key, depth)
        elif self.shape is Shape.DECORATOR:
            body = reader.read_child(payload, path, self.key, depth)
        else:
            body = None
        if body is None and self.shape is not Shape.LEAF:
            return None
        options = {o.key: reader.option(entries, o) for o in self.options} if self.options else {}
        return self.make(name, body, options, provenance)

    def make(self, name: Any, body: Any, options: dict[str, Any], provenance: Any) -> Any:
        """Construct the node dataclass."""
        kwargs = {"name": name, "provenance": provenance}
        kwargs.update(options)
        if self.shape is Shape.COMPOSITE:
            kwargs["children"] = tuple(body)
        elif self.shape is Shape.DECORATOR:
            kwargs["child"] = body
        return self.node_type(**kwargs)

    def dump_yaml(self, node: Any, dumper: Any) -> dict[str, Any]:
        """Plain data for the YAML dumper (``dumper.node(child)``, ``dumper.provenance(node)``,
        ``dumper.plain(value)``)."""
        out: dict[str, Any] = {"name": node.name}
        for option in self.options:
            out[option.key] = dumper.plain(getattr(node, option.key))
        prov = dumper.provenance(node)
        if prov:
            out["provenance"] = prov
        if self.shape is Shape.COMPOSITE:
            out[self.key] = [dumper.node(c) for c in node.children]
        elif self.shape is Shape.DECORATOR:
            out[self.key] = dumper.node(node.child)
        return out

    # ---- checks ---------------------------------------------------------------------------------
    def check(self, node: Any, path: str, checker: Any) -> None:
        """Report problems of this node itself (children are checked by the caller).

        ``checker`` offers ``error(path, message)``, ``registry`` (skills), ``spec``,
        ``problems`` (the ProblemLog).
        """
        if self.shape is Shape.COMPOSITE:
            if not isinstance(node.children, tuple):
                checker.error(path, f"{self.key} {node.name!r}: children must be a list of nodes")
            elif not node.children and path not in checker.problems.incomplete:
                checker.error(f"{path}.{self.key}", f"{self.key} {node.name!r} needs at least "
                                                    f"one child")
        for option in self.options:
            value = getattr(node, option.key, None)
            if value is None:
                continue  # a missing required option was reported by the reader
            problem = option.problem(value)
            if problem:
                checker.error(f"{path}.{option.key}", f"{self.key} {node.name!r}: {option.key} "
                                                      f"{problem}")

    def normalise(self, node: Any, registry: Any) -> Any:
        """Canonical values (floats for float options); children are handled by the caller."""
        changes = {}
        for option in self.options:
            value = getattr(node, option.key, None)
            fixed = option.normalise(value)
            if fixed is not value:
                changes[option.key] = fixed
        if not changes:
            return node
        return replace(node, **changes)

    def inputs(self, node: Any, registry: Any) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(inputs, outputs)``: port -> value of a leaf (blackboard reads and writes)."""
        return {}, {}

    # ---- py_trees -------------------------------------------------------------------------------
    def build_node(self, node: Any, ctx: Any) -> Any:
        """The behaviour for ``node``: builds the children with ``ctx.build(child)``, then
        :meth:`build`. ``ctx`` offers ``build(node, bindings=None)``, ``bindings``, ``registry``,
        ``spec``."""
        return self.build(node, [ctx.build(c) for c in _children(node)], ctx)

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        """The py_trees behaviour for ``node`` given its children's behaviours."""
        raise NotImplementedError(f"node kind {self.key!r} has no py_trees build")

    # ---- BT.CPP XML -----------------------------------------------------------------------------
    def xml_element(self, node: Any, writer: Any) -> tuple[str, list[tuple[str, str]]]:
        """``(tag, attributes)`` of the XML element (children are written by the caller)."""
        attrs = [("name", node.name)]
        attrs += [(o.xml_name, o.encode(getattr(node, o.key))) for o in self.options]
        assert self.xml_tag is not None
        return self.xml_tag, attrs

    def read_xml(self, reader: Any, elem: Any, attrs: dict[str, str], path: str, depth: int,
                 name: str, provenance: Any) -> Any:
        """A node from an XML element (``attrs``: its attributes without ``name``).

        ``reader`` offers ``err(elem, message)``, ``node(elem, path, depth)``, ``problems``,
        ``registry``.
        """
        options: dict[str, Any] = {}
        by_xml = {o.xml_name: o for o in self.options}
        for key, text in attrs.items():
            option = by_xml.get(key)
            if option is None:
                reader.err(elem, f"unsupported attribute {key!r} on <{elem.tag}>")
                continue
            try:
                options[option.key] = option.decode(text)
            except ValueError:
                reader.err(elem, f"{key}={text!r} is not {_a(option.type)}")
                options[option.key] = None
        for option in self.options:
            if option.key not in options:
                if option.required:
                    reader.err(elem, f"<{elem.tag}> needs {option.xml_name}")
                options[option.key] = None if option.required else option.default
        if self.shape is Shape.LEAF:
            if elem.children:
                reader.err(elem, f"<{elem.tag}> must not have children")
            return self.make(name, None, options, provenance)
        kids = []
        for i, child_elem in enumerate(elem.children):
            child_path = f"{path}.{self.key}[{i}]" if self.shape is Shape.COMPOSITE \
                else f"{path}.{self.key}"
            child = reader.node(child_elem, child_path, depth + 1)
            if child is not None:
                kids.append(child)
            elif self.shape is Shape.COMPOSITE:
                reader.problems.incomplete.add(path)
        if self.shape is Shape.COMPOSITE:
            return self.make(name, tuple(kids), options, provenance)
        if len(elem.children) != 1:
            reader.err(elem, f"<{elem.tag}> must have exactly one child, found "
                             f"{len(elem.children)}")
            return None
        if not kids:
            return None
        return self.make(name, kids[0], options, provenance)

    def xml_ports(self, node: Any, writer: Any) -> list[tuple[str, str, str]]:
        """TreeNodesModel ports ``(direction, name, type)`` of a non-standard element."""
        return []

    # ---- show -----------------------------------------------------------------------------------
    def label(self, node: Any, params: dict[str, Any]) -> str:
        """One line for ``pbd-bt show`` (``params``: a leaf's parameters after remapping)."""
        opts = " ".join(f"{o.key}={getattr(node, o.key)}" for o in self.options)
        return f"[{self.key}{' ' + opts if opts else ''}] {node.name}"


def _children(node: Any) -> tuple[Any, ...]:
    if hasattr(node, "children"):
        return tuple(node.children)
    if hasattr(node, "child"):
        return (node.child,)
    return ()


def _a(tp: type) -> str:
    return {int: "an integer", float: "a number", str: "a string"}.get(tp, tp.__name__)


class KindRegistry(LoadsPluginsOnce):
    """Kind key -> NodeKind instance, with lookups by node, by node type and by XML tag."""

    def __init__(self) -> None:
        self._kinds: dict[str, NodeKind] = {}
        self._by_type: dict[type, NodeKind] = {}
        self._by_tag: dict[str, NodeKind] = {}
        self._origins: dict[str, str] = {}
        self._init_plugin_state()

    def register(self, cls: type[NodeKind], *, override: bool = False,
                 origin: str | None = None) -> type[NodeKind]:
        """Register a NodeKind subclass (an instance is kept). Returns ``cls``."""
        if not (inspect.isclass(cls) and issubclass(cls, NodeKind)) or cls is NodeKind:
            raise KindRegistrationError(f"{cls!r} is not a subclass of NodeKind")
        key = cls.key
        if not isinstance(key, str) or not key.isidentifier() or key in ("name", "provenance"):
            raise KindRegistrationError(f"{cls.__name__}: kind key {key!r} must be an identifier "
                                        f"other than name/provenance")
        if not isinstance(getattr(cls.node_type, "kind", None), str) \
                or cls.node_type.kind != key:
            raise KindRegistrationError(f"{cls.__name__}: node_type {cls.node_type!r} must have "
                                        f"kind = {key!r}")
        kind = cls()
        tags = ([cls.xml_tag] if cls.xml_tag else []) + list(cls.xml_aliases)
        with self._lock:
            existing = self._kinds.get(key)
            if existing is not None and type(existing) is not cls and not override:
                raise KindRegistrationError(
                    f"node kind {key!r} is already registered by {_qualname(type(existing))}; "
                    f"cannot register {_qualname(cls)} (pass override=True to replace it)")
            for tag in tags:
                other = self._by_tag.get(tag)
                if other is not None and other.key != key and not override:
                    raise KindRegistrationError(f"XML element <{tag}> is already read by kind "
                                                f"{other.key!r}")
            if existing is not None:
                self.unregister(key)
            self._kinds[key] = kind
            self._by_type[cls.node_type] = kind
            for tag in tags:
                self._by_tag[tag] = kind
            self._origins[key] = origin or cls.__module__
        return cls

    def unregister(self, key: str) -> None:
        with self._lock:
            kind = self._kinds.pop(key, None)
            if kind is None:
                return
            self._by_type.pop(kind.node_type, None)
            for tag in [t for t, k in self._by_tag.items() if k is kind]:
                del self._by_tag[tag]
            self._origins.pop(key, None)

    def copy(self) -> "KindRegistry":
        other = KindRegistry()
        with self._lock:
            other._kinds = dict(self._kinds)
            other._by_type = dict(self._by_type)
            other._by_tag = dict(self._by_tag)
            other._origins = dict(self._origins)
            other._plugins_loaded = self._plugins_loaded
        return other

    # ---- lookup ---------------------------------------------------------------------------------
    def __contains__(self, key: object) -> bool:
        return key in self._kinds

    def __iter__(self) -> Iterator[NodeKind]:
        return iter(list(self._kinds.values()))

    def keys(self) -> list[str]:
        return list(self._kinds)

    def get(self, key: str) -> NodeKind:
        try:
            return self._kinds[key]
        except (KeyError, TypeError):
            raise KeyError(f"unknown node kind {key!r} (registered: {', '.join(self._kinds)})") \
                from None

    def of(self, node: Any) -> NodeKind | None:
        """The kind of a node instance (None if its type is not registered)."""
        return self._by_type.get(type(node))

    def for_tag(self, tag: str) -> NodeKind | None:
        """The kind that reads the XML element ``tag`` (None if none does)."""
        return self._by_tag.get(tag)

    def origin(self, key: str) -> str:
        return self._origins.get(key, "")

    # ---- discovery ------------------------------------------------------------------------------
    def load_plugins(self, entry_points: Iterable[Any] | None = None) -> list[str]:
        """Load the built-in kinds, then ``pbd_bt.node_kinds`` entry points (or the given ones).
        Returns the keys registered by this call."""
        before = set(self._kinds)
        if entry_points is None:
            self._plugins_loaded = True
            importlib.import_module(BUILTIN_MODULE)  # the built-ins register into the default
            entry_points = metadata.entry_points(group=ENTRY_POINT_GROUP)
        for ep in sorted(entry_points, key=lambda e: e.name):
            label = f"{ep.name} = {ep.value}"
            try:
                obj = ep.load()
            except Exception as exc:
                raise KindRegistrationError(f"node-kind entry point '{label}' (group "
                                            f"{ENTRY_POINT_GROUP}) failed to import: "
                                            f"{type(exc).__name__}: {exc}") from exc
            if inspect.ismodule(obj):
                continue
            if inspect.isclass(obj) and issubclass(obj, NodeKind) and obj is not NodeKind:
                if type(self._kinds.get(obj.key)) is not obj:
                    self.register(obj, origin=f"entry point {label}")
                continue
            raise KindRegistrationError(f"node-kind entry point '{label}' points at {obj!r}, "
                                        f"neither a module nor a NodeKind subclass")
        return [k for k in self._kinds if k not in before]



def _qualname(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


_DEFAULT = KindRegistry()


def default_kinds(*, load_plugins: bool = True) -> KindRegistry:
    """The process-wide kind registry; the first call loads the built-ins and entry points."""
    if load_plugins:
        _DEFAULT.ensure_plugins()
    return _DEFAULT


def register_kind(cls: K | None = None, *, override: bool = False,
                  registry: KindRegistry | None = None) -> Any:
    """Class decorator: ``@register_kind`` or ``@register_kind(override=True)``. Registers into
    the default registry unless ``registry`` is given."""

    def decorator(kind_cls: K) -> K:
        (registry if registry is not None else _DEFAULT).register(kind_cls, override=override)  # type: ignore[arg-type]
        return kind_cls

    return decorator(cls) if cls is not None else decorator


def kind_of(node: Any, kinds: KindRegistry | None = None) -> NodeKind | None:
    """The registered kind of ``node`` (None if not a registered node type)."""
    return (kinds or default_kinds()).of(node)
