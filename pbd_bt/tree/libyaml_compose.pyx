# cython: language_level=3, boundscheck=False, wraparound=False
"""libyaml's C parser composed straight into line-marked nodes, strictly (owns the hot path of
reading a tree file; :mod:`pbd_bt.tree.yaml_io` owns everything around it).

PyYAML's C loader (``yaml.CSafeLoader``) hands every parser event to Python as an instance of a
Python class (``yaml.events.ScalarEvent`` ...), about 1 µs each, which alone cost half of the 5 ms
budget for a 20-action tree file. Here the events of libyaml (the same library PyYAML binds) are
read in C and only the result is built as Python objects: one :class:`YNode` per value with its
1-based line. Nothing is constructed from the document: plain scalars are typed by a Python
callback (YAML 1.1's implicit types, one call per distinct scalar), and the first anchor, alias,
tag, second document or nesting deeper than ``depth_limit`` stops the parse with its line.
"""

from cpython.unicode cimport PyUnicode_DecodeUTF8
from cpython.dict cimport PyDict_GetItem, PyDict_SetItem, PyDict_Contains
from cpython.list cimport PyList_Append
from cpython.ref cimport PyObject


cdef extern from "yaml.h":
    ctypedef unsigned char yaml_char_t
    ctypedef enum yaml_event_type_t:
        YAML_NO_EVENT
        YAML_STREAM_START_EVENT
        YAML_STREAM_END_EVENT
        YAML_DOCUMENT_START_EVENT
        YAML_DOCUMENT_END_EVENT
        YAML_ALIAS_EVENT
        YAML_SCALAR_EVENT
        YAML_SEQUENCE_START_EVENT
        YAML_SEQUENCE_END_EVENT
        YAML_MAPPING_START_EVENT
        YAML_MAPPING_END_EVENT
    ctypedef enum yaml_error_type_t:
        YAML_NO_ERROR
        YAML_MEMORY_ERROR
        YAML_READER_ERROR
        YAML_SCANNER_ERROR
        YAML_PARSER_ERROR
    ctypedef enum yaml_encoding_t:
        YAML_UTF8_ENCODING
    ctypedef struct yaml_mark_t:
        size_t index
        size_t line
        size_t column
    ctypedef struct yaml_event_scalar_t:
        yaml_char_t *anchor
        yaml_char_t *tag
        yaml_char_t *value
        size_t length
        int plain_implicit
        int quoted_implicit
    ctypedef struct yaml_event_collection_t:
        yaml_char_t *anchor
        yaml_char_t *tag
    ctypedef struct yaml_event_alias_t:
        yaml_char_t *anchor
    ctypedef union yaml_event_data_t:
        yaml_event_scalar_t scalar
        yaml_event_collection_t sequence_start
        yaml_event_collection_t mapping_start
        yaml_event_alias_t alias
    ctypedef struct yaml_event_t:
        yaml_event_type_t type
        yaml_event_data_t data
        yaml_mark_t start_mark
        yaml_mark_t end_mark
    ctypedef struct yaml_parser_t:
        yaml_error_type_t error
        char *problem
        size_t problem_offset
        int problem_value
        yaml_mark_t problem_mark
        char *context
        yaml_mark_t context_mark
    int yaml_parser_initialize(yaml_parser_t *parser)
    void yaml_parser_delete(yaml_parser_t *parser)
    void yaml_parser_set_input_string(yaml_parser_t *parser, const unsigned char *input,
                                      size_t size)
    void yaml_parser_set_encoding(yaml_parser_t *parser, yaml_encoding_t encoding)
    int yaml_parser_parse(yaml_parser_t *parser, yaml_event_t *event)
    void yaml_event_delete(yaml_event_t *event)


cdef class YNode:
    """A composed YAML value with its 1-based line: kind is 'map' (value: key -> (key line,
    YNode)), 'seq' (list of YNode) or 'scalar' (a Python str/int/float/bool/None)."""

    cdef public str kind
    cdef public object value
    cdef public int line

    def __init__(self, str kind, value, int line):
        self.kind = kind
        self.value = value
        self.line = line

    def __repr__(self):
        return f"YNode({self.kind!r}, {self.value!r}, line={self.line})"


class Rejected(Exception):
    """The document uses what a tree file may not (anchor, alias, tag, a second document, too
    deep a nesting): ``message`` and the 1-based ``line``."""

    def __init__(self, str message, int line):
        super().__init__(message)
        self.message = message
        self.line = line


class Malformed(Exception):
    """libyaml could not read the text: ``kind`` is 'reader' (a byte or character it refuses;
    ``offset`` in bytes of the UTF-8 text, ``value`` the code) or 'syntax' (``problem`` at
    ``line``, inside ``context`` that began at ``context_line``; lines 1-based)."""

    def __init__(self, str kind, str problem, line, context=None, context_line=None,
                 offset=None, value=None):
        super().__init__(problem)
        self.kind = kind
        self.problem = problem
        self.line = line
        self.context = context
        self.context_line = context_line
        self.offset = offset
        self.value = value


#: First characters of YAML 1.1's implicit non-string scalars (null ~, bools y/n/t/f/o, numbers,
#: '<<' merge and '=' value keys); only plain scalars starting with one go to the callback.
MAYBE_TYPED = "yYnNtTfFoO-+0123456789.~<="
cdef bint _maybe_typed[256]
for _c in range(256):
    _maybe_typed[_c] = chr(_c) in MAYBE_TYPED


cdef str _KIND_MAP = "map"
cdef str _KIND_SEQ = "seq"
cdef str _KIND_SCALAR = "scalar"


cdef inline YNode _node(str kind, object value, int line):
    cdef YNode n = YNode.__new__(YNode)
    n.kind = kind
    n.value = value
    n.line = line
    return n


cdef inline str _text(const char *value):
    return PyUnicode_DecodeUTF8(value, len(value), "replace")


cdef object _refuse(char *anchor, char *tag, int line):
    if anchor != NULL:
        raise Rejected(f"YAML anchors (&{_text(anchor)}) are not allowed in tree files", line)
    raise Rejected(f"YAML tags are not allowed in tree files (found {_text(tag)!r}); tree files "
                   f"are plain data", line)


cdef object _raise_parser_error(yaml_parser_t *parser):
    if parser.error == YAML_MEMORY_ERROR:
        raise MemoryError("libyaml ran out of memory")
    problem = _text(parser.problem) if parser.problem != NULL else "unknown problem"
    if parser.error == YAML_READER_ERROR:
        raise Malformed("reader", problem, None, offset=parser.problem_offset,
                        value=parser.problem_value)
    context = _text(parser.context) if parser.context != NULL else None
    context_line = parser.context_mark.line + 1 if parser.context != NULL else None
    raise Malformed("syntax", problem, parser.problem_mark.line + 1, context, context_line)


cdef class _Frame:
    # An open collection: its node, its container, whether it is a mapping, the pending key
    # (or NOKEY / BADKEY) and the key's line, and whether it is itself a (rejected) mapping key.
    cdef YNode node
    cdef object container
    cdef bint is_map
    cdef object pending
    cdef int key_line
    cdef bint as_key


cdef inline void _put(_Frame cur, YNode node, list problems, object nokey, object badkey):
    # the value of the pending key in an open mapping (a duplicate key is reported, first kept)
    cdef object key = cur.pending
    cdef object first
    if key is not badkey:
        if PyDict_Contains(cur.container, key):
            first = (<dict>cur.container)[key]
            problems.append((f"duplicate key {key!r} (first at line {first[0]})", cur.key_line))
        else:
            PyDict_SetItem(cur.container, key, (cur.key_line, node))
    cur.pending = nokey


def compose(str text, object plain_scalar, int depth_limit, object nokey, object badkey,
            list problems):
    """The document in ``text`` as YNodes (None if it has none). Non-fatal problems are appended
    to ``problems`` as ``(message, line)`` (a non-string or collection key, a duplicate key: the
    parse goes on so that all are reported); raises :class:`Rejected` or :class:`Malformed`.

    ``plain_scalar(str)`` types a plain scalar; ``nokey`` / ``badkey`` are the caller's markers
    for "no key pending" and "a rejected key pending" (kept out of the returned mappings)."""
    cdef bytes data = text.encode("utf-8")
    cdef yaml_parser_t parser
    cdef yaml_event_t event
    cdef dict typed = {}
    cdef list stack = []
    cdef _Frame cur = None
    cdef _Frame frame
    cdef YNode node = None
    cdef YNode root = None
    cdef int depth = 0
    cdef int docs = 0
    cdef int line
    cdef int etype
    cdef bint done = False
    cdef bint is_map
    cdef object value
    cdef PyObject *known
    cdef char *anchor
    cdef char *tag
    if yaml_parser_initialize(&parser) == 0:
        raise MemoryError("libyaml could not start a parser")
    yaml_parser_set_input_string(&parser, <const unsigned char *>data, len(data))
    yaml_parser_set_encoding(&parser, YAML_UTF8_ENCODING)
    try:
        while not done:
            if yaml_parser_parse(&parser, &event) == 0:
                _raise_parser_error(&parser)
            try:
                etype = event.type
                line = event.start_mark.line + 1
                if etype == YAML_SCALAR_EVENT:
                    anchor = <char *>event.data.scalar.anchor
                    tag = <char *>event.data.scalar.tag
                    if anchor != NULL or tag != NULL:
                        _refuse(anchor, tag, line)
                    value = PyUnicode_DecodeUTF8(<char *>event.data.scalar.value,
                                                 event.data.scalar.length, "strict")
                    # A plain scalar that starts with none of the characters YAML 1.1's implicit
                    # types start with is a string (most of a tree file: keys and names).
                    if event.data.scalar.plain_implicit and (
                            event.data.scalar.length == 0
                            or _maybe_typed[event.data.scalar.value[0]]):
                        known = PyDict_GetItem(typed, value)
                        if known == NULL:
                            typed_value = plain_scalar(value)
                            PyDict_SetItem(typed, value, typed_value)
                            value = typed_value
                        else:
                            value = <object>known
                    if cur is not None and cur.is_map:
                        if cur.pending is nokey:  # a mapping key
                            if type(value) is str:
                                cur.pending = value
                            else:
                                problems.append((f"mapping key {value!r} is not a string "
                                                 f"(quote it)", line))
                                cur.pending = badkey
                            cur.key_line = line
                            continue
                        _put(cur, _node(_KIND_SCALAR, value, line), problems, nokey, badkey)
                        continue
                    node = _node(_KIND_SCALAR, value, line)
                    if cur is not None:
                        PyList_Append(cur.container, node)
                        continue
                    root = node
                elif etype == YAML_MAPPING_START_EVENT or etype == YAML_SEQUENCE_START_EVENT:
                    is_map = etype == YAML_MAPPING_START_EVENT
                    if is_map:
                        anchor = <char *>event.data.mapping_start.anchor
                        tag = <char *>event.data.mapping_start.tag
                    else:
                        anchor = <char *>event.data.sequence_start.anchor
                        tag = <char *>event.data.sequence_start.tag
                    if anchor != NULL or tag != NULL:
                        _refuse(anchor, tag, line)
                    if depth >= depth_limit:
                        raise Rejected("nesting too deep", line)
                    frame = _Frame.__new__(_Frame)
                    frame.container = {} if is_map else []
                    frame.node = _node(_KIND_MAP if is_map else _KIND_SEQ, frame.container, line)
                    frame.is_map = is_map
                    frame.pending = nokey
                    frame.key_line = 0
                    frame.as_key = cur is not None and cur.is_map and cur.pending is nokey
                    if frame.as_key:  # a collection as a mapping key
                        problems.append(("mapping keys must be plain strings", line))
                        cur.pending = badkey
                        cur.key_line = line
                    if cur is not None:
                        stack.append(cur)
                    cur = frame
                    depth += 1
                elif etype == YAML_MAPPING_END_EVENT or etype == YAML_SEQUENCE_END_EVENT:
                    frame = cur
                    cur = stack.pop() if stack else None
                    depth -= 1
                    if frame.as_key:  # it was a (rejected) key: the value comes next
                        continue
                    if cur is None:
                        root = frame.node
                    elif cur.is_map:
                        _put(cur, frame.node, problems, nokey, badkey)
                    else:
                        PyList_Append(cur.container, frame.node)
                elif etype == YAML_ALIAS_EVENT:
                    raise Rejected("YAML aliases (*name) are not allowed in tree files", line)
                elif etype == YAML_DOCUMENT_START_EVENT:
                    docs += 1
                    if docs > 1:
                        raise Rejected("malformed YAML: expected a single document in the "
                                       "stream but found another document", line)
                elif etype == YAML_STREAM_END_EVENT:
                    done = True
            finally:
                yaml_event_delete(&event)
    finally:
        yaml_parser_delete(&parser)
    return root
