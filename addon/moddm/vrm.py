"""The humanoid bone table of a VRM avatar (a glTF binary): which node plays hips, leftUpperArm, ... Read without
Blender, since Blender's glTF importer drops the table and the bone names alone may be anything."""
import json
import struct

_MAGIC = b"glTF"
_JSON = 0x4E4F534A  # chunk type "JSON"
_BLENDER_NAME_BYTES = 63  # Blender truncates longer names, the importer's bones included


class VrmError(ValueError):
    pass


def _json_chunk(path, data):
    def fail(what):
        raise VrmError(f"VRM file '{path}': {what}")
    if len(data) < 12:
        fail(f"{len(data)} bytes, shorter than the 12-byte glTF binary header")
    magic, version, length = struct.unpack_from("<4sII", data)
    if magic != _MAGIC:
        fail(f"not a glTF binary (.vrm/.glb): starts with {magic!r}, not b'glTF'")
    if version != 2:
        fail(f"glTF binary version {version}; only version 2 is read")
    if length != len(data):
        fail(f"the header gives {length} bytes but the file has {len(data)} (truncated or damaged)")
    if length < 20:
        fail("no chunk after the header (a glTF binary starts with its JSON chunk)")
    json_size, kind = struct.unpack_from("<II", data, 12)
    if kind != _JSON:
        fail(f"the first chunk has type 0x{kind:08X}, not JSON (0x{_JSON:08X})")
    if 20 + json_size > length:
        fail(f"the JSON chunk claims {json_size} bytes but only {length - 20} follow (truncated)")
    offset = 20 + json_size
    while offset < length:  # the rest must be whole chunks (the binary buffer)
        if offset + 8 > length:
            fail(f"a chunk header at byte {offset} is cut off (truncated)")
        size, _ = struct.unpack_from("<II", data, offset)
        if offset + 8 + size > length:
            fail(f"the chunk at byte {offset} claims {size} bytes but only {length - offset - 8} follow (truncated)")
        offset += 8 + size
    try:
        gltf = json.loads(data[20:20 + json_size].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        fail(f"the JSON chunk is not valid JSON ({error})")
    if not isinstance(gltf, dict):
        fail("the JSON chunk is not a glTF object")
    return gltf


def node_name(node, index):
    """The name Blender's glTF importer gives the bone of a node: its name, else Node_<index>, cut to 63 bytes."""
    name = node.get("name") or f"Node_{index}"
    return name.encode("utf-8")[:_BLENDER_NAME_BYTES].decode("utf-8", "ignore")


def read_humanoid(path):
    """{VRM humanoid bone name (hips, leftUpperArm, ...): bone name as Blender's glTF importer names the node},
    from a VRM 0.x (extensions.VRM) or 1.0 (extensions.VRMC_vrm) file. A VrmError names the file and the fault."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as error:
        raise VrmError(f"cannot read VRM file '{path}': {error.strerror}") from None
    gltf = _json_chunk(path, data)
    extensions = gltf.get("extensions") or {}
    if "VRMC_vrm" in extensions:  # VRM 1.0: {"hips": {"node": 3}, ...}
        where = "extensions.VRMC_vrm.humanoid.humanBones"
        bones = ((extensions["VRMC_vrm"].get("humanoid") or {}).get("humanBones"))
        pairs = [(name, entry.get("node") if isinstance(entry, dict) else None)
                 for name, entry in bones.items()] if isinstance(bones, dict) else None
    elif "VRM" in extensions:  # VRM 0.x: [{"bone": "hips", "node": 3}, ...]
        where = "extensions.VRM.humanoid.humanBones"
        bones = ((extensions["VRM"].get("humanoid") or {}).get("humanBones"))
        pairs = [(entry.get("bone"), entry.get("node")) if isinstance(entry, dict) else (None, None)
                 for entry in bones] if isinstance(bones, list) else None
    else:
        raise VrmError(f"VRM file '{path}': no humanoid table (neither extensions.VRMC_vrm, VRM 1.0, nor "
                       "extensions.VRM, VRM 0.x): a plain glTF, not a VRM avatar")
    if not pairs:
        raise VrmError(f"VRM file '{path}': {where} is missing or empty")
    nodes = gltf.get("nodes") or []
    out = {}
    for name, node in pairs:
        if not isinstance(name, str) or not isinstance(node, int) or isinstance(node, bool):
            raise VrmError(f"VRM file '{path}': {where} has an entry without a bone name and a node index "
                           f"({name!r}, {node!r})")
        if not 0 <= node < len(nodes):
            raise VrmError(f"VRM file '{path}': {where}: {name} names node {node}, but the file has {len(nodes)} nodes")
        out[name] = node_name(nodes[node], node)
    return out
