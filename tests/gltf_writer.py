"""A small glTF 2.0 writer for the tests: any accessor layout, any extension, .gltf or .glb.

It writes what the specification allows, byte by byte, so that each test can state a feature's
right answer from the specification and compare the reader's output with it."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

CTYPE = {np.dtype(np.int8): 5120, np.dtype(np.uint8): 5121, np.dtype(np.int16): 5122, np.dtype(np.uint16): 5123,
         np.dtype(np.uint32): 5125, np.dtype(np.float32): 5126}
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


class Gltf:
    """Build a document: `accessor` adds data, `doc` is the JSON, `write` saves it."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.doc: dict = {"asset": {"version": "2.0"}, "buffers": [], "bufferViews": [], "accessors": [],
                          "meshes": [], "nodes": [], "scenes": [{"nodes": []}], "scene": 0}

    def view(self, data: bytes, stride: int | None = None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        v = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if stride:
            v["byteStride"] = stride
        self.blob += data
        self.doc["bufferViews"].append(v)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, arr, *, normalized: bool = False, stride: int | None = None, **extra) -> int:
        """Add an array (count, n) of its own dtype; stride pads each element to that many bytes."""
        arr = np.asarray(arr)
        arr2 = arr.reshape(len(arr), -1)
        elem = arr2.shape[1] * arr2.dtype.itemsize
        if stride:
            rows = np.zeros((len(arr2), stride), np.uint8)
            rows[:, :elem] = np.ascontiguousarray(arr2).view(np.uint8).reshape(len(arr2), elem)
            data = rows.tobytes()
        else:
            data = np.ascontiguousarray(arr2).tobytes()
        a = {"bufferView": self.view(data, stride), "componentType": CTYPE[arr2.dtype], "count": len(arr2),
             "type": TYPES[arr2.shape[1]]}
        if normalized:
            a["normalized"] = True
        if arr2.dtype == np.float32 and arr2.shape[1] == 3:
            a["min"], a["max"] = arr2.min(0).tolist(), arr2.max(0).tolist()
        a.update(extra)
        self.doc["accessors"].append(a)
        return len(self.doc["accessors"]) - 1

    def mesh(self, primitives: list[dict], **extra) -> int:
        self.doc["meshes"].append({"primitives": primitives, **extra})
        return len(self.doc["meshes"]) - 1

    def node(self, root: bool = True, **fields) -> int:
        self.doc["nodes"].append(fields)
        i = len(self.doc["nodes"]) - 1
        if root:
            self.doc["scenes"][0]["nodes"].append(i)
        return i

    def add(self, key: str, obj: dict) -> int:
        self.doc.setdefault(key, []).append(obj)
        return len(self.doc[key]) - 1

    def texture(self, png: bytes | None = None, *, uri: str | None = None, sampler: dict | None = None, **extra) -> int:
        image = {"uri": uri} if uri else {"uri": "data:image/png;base64," + base64.b64encode(png).decode()}
        tex = {"source": self.add("images", image), **extra}
        if sampler is not None:
            tex["sampler"] = self.add("samplers", sampler)
        return self.add("textures", tex)

    def use(self, *names: str, required: bool = False) -> None:
        for n in names:
            self.doc.setdefault("extensionsUsed", []).append(n)
            if required:
                self.doc.setdefault("extensionsRequired", []).append(n)

    def write(self, path: Path) -> Path:
        doc = json.loads(json.dumps(self.doc))
        if path.suffix == ".glb":
            doc["buffers"] = [{"byteLength": len(self.blob)}] + doc["buffers"]
            js = json.dumps(doc).encode()
            js += b" " * (-len(js) % 4)
            bin_ = bytes(self.blob) + b"\0" * (-len(self.blob) % 4)
            out = b"glTF" + struct.pack("<II", 2, 12 + 8 + len(js) + 8 + len(bin_))
            out += struct.pack("<I", len(js)) + b"JSON" + js + struct.pack("<I", len(bin_)) + b"BIN\0" + bin_
            path.write_bytes(out)
        else:
            doc["buffers"] = [{"byteLength": len(self.blob), "uri": "data:application/octet-stream;base64,"
                               + base64.b64encode(bytes(self.blob)).decode()}] + doc["buffers"]
            path.write_text(json.dumps(doc))
        return path
