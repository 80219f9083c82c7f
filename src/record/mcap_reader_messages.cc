// McapReader's message side: the channels' message counts and log times, and the message
// cursor (chunks through their indexes, or the data section record by record). Opening the file
// and its summary: mcap_reader.cc.
#include <algorithm>
#include <utility>

#include "record/mcap_format.h"
#include "record/mcap_reader.h"
#include "record/mcap_records.h"

namespace needlepick::record {

using namespace mcap;

const McapChannel* McapReader::channel(std::string_view topic) const {
  for (const auto& [id, c] : channels_) {
    if (c.topic == topic) return &c;
  }
  return nullptr;
}

Result<std::uint64_t> McapReader::message_count(std::uint16_t channel_id) {
  if (!summary_used_) {
    const auto it = scanned_counts_.find(channel_id);
    return it == scanned_counts_.end() ? std::uint64_t{0} : it->second;
  }
  if (statistics_ && !statistics_->channel_message_counts.empty()) {
    const auto it = statistics_->channel_message_counts.find(channel_id);
    return it == statistics_->channel_message_counts.end() ? std::uint64_t{0} : it->second;
  }
  Result<std::vector<std::uint64_t>> times = log_times(channel_id);
  if (!times) return times.status();
  return static_cast<std::uint64_t>(times->size());
}

Result<std::vector<std::uint64_t>> McapReader::log_times(std::uint16_t channel_id) {
  if (!summary_used_ || chunk_indexes_.empty()) {
    if (summary_used_) {
      // A summary without Chunk Indexes: the messages are outside chunks; read them.
      std::vector<std::uint64_t> times;
      const std::set<std::uint16_t> saved = wanted_;
      rewind({channel_id});
      for (;;) {
        Result<std::optional<McapMessage>> m = next();
        if (!m) return m.status();
        if (!m->has_value()) break;
        times.push_back((*m)->log_time_ns);
      }
      rewind(saved);
      std::sort(times.begin(), times.end());
      return times;
    }
    const auto it = scanned_log_times_.find(channel_id);
    return it == scanned_log_times_.end() ? std::vector<std::uint64_t>{} : it->second;
  }
  std::vector<std::uint64_t> times;
  const MessageSink collect = [&](McapMessage&& m) {
    if (m.channel_id == channel_id) times.push_back(m.log_time_ns);
  };
  for (const ChunkIndex& c : chunk_indexes_) {
    if (c.message_index_offsets.empty()) {
      // No message index for this chunk: read it.
      if (Status s = read_chunk(c.chunk_start_offset, &collect); !s) return s;
      continue;
    }
    const auto it = c.message_index_offsets.find(channel_id);
    if (it == c.message_index_offsets.end()) continue;
    Record r;
    if (Status s = read_record(it->second, data_end_, options_.max_record_bytes, r); !s) return s;
    FieldReader f(r.content, Opcode::kMessageIndex);
    const std::uint16_t id = f.u16("channel_id");
    FieldReader entries(f.prefixed32("records"), Opcode::kMessageIndex);
    if (!f.ok()) return error(it->second, f.problem());
    if (r.opcode != Opcode::kMessageIndex || id != channel_id) {
      return error(it->second, "the Chunk Index of the chunk at offset " +
                                   std::to_string(c.chunk_start_offset) + " points at a " +
                                   opcode_text(r.opcode) + " record of channel " +
                                   std::to_string(id) + ", not the Message Index of channel " +
                                   std::to_string(channel_id));
    }
    while (!entries.at_end()) {
      const std::uint64_t log_time = entries.u64("records");
      (void)entries.u64("records");  // the offset in the chunk
      if (!entries.ok()) return error(it->second, entries.problem());
      times.push_back(log_time);
    }
  }
  std::sort(times.begin(), times.end());
  return times;
}

void McapReader::rewind(const std::set<std::uint16_t>& channel_ids) {
  wanted_ = channel_ids;
  next_chunk_ = 0;
  next_offset_ = data_begin_;
  pending_.clear();
  pending_next_ = 0;
  failed_ = Status::ok();
}

Result<std::optional<McapMessage>> McapReader::next() {
  if (!failed_) return failed_;
  while (pending_next_ >= pending_.size()) {
    pending_.clear();
    pending_next_ = 0;
    if (cursor_done()) return std::optional<McapMessage>{};
    if (Status s = load_next_block(); !s) {
      failed_ = s;
      return s;
    }
  }
  return std::optional<McapMessage>{std::move(pending_[pending_next_++])};
}

bool McapReader::indexed_cursor() const { return summary_used_ && !chunk_indexes_.empty(); }

bool McapReader::cursor_done() const {
  return indexed_cursor() ? next_chunk_ >= chunk_indexes_.size() : next_offset_ >= data_end_;
}

Status McapReader::load_next_block() {
  if (!indexed_cursor()) return load_linear_block();
  // The chunks by the index, skipping those that hold none of the channels asked for.
  while (next_chunk_ < chunk_indexes_.size()) {
    const ChunkIndex& c = chunk_indexes_[next_chunk_++];
    const bool skip = !wanted_.empty() && !c.message_index_offsets.empty() &&
                      std::none_of(wanted_.begin(), wanted_.end(), [&](std::uint16_t id) {
                        return c.message_index_offsets.count(id) != 0;
                      });
    if (!skip) return load_chunk_messages(c.chunk_start_offset);
  }
  return Status::ok();
}

Status McapReader::load_chunk_messages(std::uint64_t chunk_offset) {
  const MessageSink keep = keep_wanted();
  return read_chunk(chunk_offset, &keep);
}

McapReader::MessageSink McapReader::keep_wanted() {
  return [this](McapMessage&& m) {
    if (wanted_.empty() || wanted_.count(m.channel_id)) pending_.push_back(std::move(m));
  };
}

Status McapReader::load_linear_block() {
  // One record of the data section: a Message outside chunks, or a chunk's messages.
  while (next_offset_ < data_end_ && pending_.empty()) {
    const std::uint64_t at = next_offset_;
    std::string prefix;
    if (Status s = read_at(at, kRecordPrefixBytes, prefix); !s) return s;
    const auto opcode = static_cast<Opcode>(prefix[0]);
    const std::uint64_t limit =
        opcode == Opcode::kChunk ? options_.max_chunk_bytes : options_.max_record_bytes;
    Record r;
    if (Status s = read_record(at, data_end_, limit, r); !s) return s;
    next_offset_ = at + kRecordPrefixBytes + r.content.size();
    const MessageSink keep = keep_wanted();
    if (opcode == Opcode::kChunk) {
      if (Status s = walk_chunk_record(r, &keep); !s) return s;
    } else if (Status s = add_record(opcode, r.content, {at, std::nullopt}, &keep); !s) {
      return s;
    }
  }
  return Status::ok();
}

}  // namespace needlepick::record
