"""The MCAP sink: the project's own topics as JSON messages with JSON Schema,
Foxglove's scene and transform topics as protobuf messages with their
published schemas (``mcap-protobuf-support`` registers them), in one MCAP
file (zstd chunks, a summary with statistics, the run's metadata, the
resolved config as an attachment); and reading MCAP files back with mcap's
own reader."""

import json
import os

from .sink import T0_NS, FileSink

MCAP_NAME = "run.mcap"


def schema_of(record, title):
    """A JSON Schema for records shaped like ``record`` (after :func:`plain`)."""

    def of(v):
        if isinstance(v, bool):
            return {"type": "boolean"}
        if isinstance(v, int):
            return {"type": "integer"}
        if isinstance(v, float) or v is None:
            return {"type": ["number", "null"]}
        if isinstance(v, str):
            return {"type": "string"}
        if isinstance(v, list):
            return {"type": "array", "items": of(v[0]) if v else {}}
        if isinstance(v, dict):
            return {"type": "object", "properties": {k: of(x) for k, x in v.items()}}
        return {}

    props = {k: of(v) for k, v in record.items()}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object", "properties": props, "required": sorted(props)}


class McapSink(FileSink):
    """JSON messages with JSON Schema in an MCAP file (zstd chunks, summary with
    statistics, metadata, the resolved config as an attachment)."""

    def __init__(self, path, metadata, config_json):
        from mcap.writer import CompressionType, Writer

        self._file = os.fdopen(self._open_tmp(path), "wb")
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="ucr3")
        self._writer.add_metadata("run", {k: str(v) for k, v in metadata.items()})
        self._writer.add_attachment(T0_NS, T0_NS, "config.json", "application/json", config_json.encode())
        self._channels = {}

    def channel(self, topic, schema_name, schema):
        if topic not in self._channels:
            sid = self._writer.register_schema(schema_name, "jsonschema", json.dumps(schema, sort_keys=True).encode())
            self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        return self._channels[topic]

    def write(self, topic, schema_name, schema, message, ns, sequence):
        ch = self.channel(topic, schema_name, schema)
        data = json.dumps(message, sort_keys=True, separators=(",", ":")).encode()
        self._writer.add_message(ch, log_time=ns, data=data, publish_time=ns, sequence=sequence)

    def write_protobuf(self, topic, message, ns, sequence):
        """A protobuf message (its class's schema registered once per topic)."""
        if topic not in self._channels:
            from mcap_protobuf.schema import register_schema

            sid = register_schema(self._writer, type(message))
            self._channels[topic] = self._writer.register_channel(topic, "protobuf", sid)
        self._writer.add_message(self._channels[topic], log_time=ns, data=message.SerializeToString(deterministic=True), publish_time=ns, sequence=sequence)

    def _flush(self):
        self._writer.flush()

    def _close(self):
        try:
            self._writer.finish()
        finally:
            self._file.close()


def read_mcap(path):
    """``(summary, metadata, {topic: [messages]}, attachments, {topic: (schema name, schema)})``
    with mcap's reader: JSON messages as dicts with their JSON Schema, protobuf
    messages decoded by ``mcap-protobuf-support`` (schema: ``"protobuf"``)."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        messages: dict[str, list] = {}
        schemas: dict[str, tuple] = {}
        decoders: dict = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if schema is None:
                raise ValueError(f"{path}: the channel {channel.topic} has no schema")
            if channel.message_encoding == "json":
                messages.setdefault(channel.topic, []).append(json.loads(message.data))
                schemas[channel.topic] = (schema.name, json.loads(schema.data))
                continue
            if schema.id not in decoders:
                decoders[schema.id] = DecoderFactory().decoder_for(channel.message_encoding, schema)
            messages.setdefault(channel.topic, []).append(decoders[schema.id](message.data))
            schemas[channel.topic] = (schema.name, schema.encoding)
    return summary, metadata, messages, attachments, schemas


def mcap_ok(path):
    try:
        from mcap.reader import make_reader

        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        return summary is not None and summary.statistics is not None and summary.statistics.message_count > 0
    except Exception:
        return False
