#include "pipeline/mcap_recorder.h"

#include <unistd.h>

#include <system_error>
#include <utility>

namespace needlepick::pipeline {

McapRecorder::McapRecorder(std::filesystem::path path, std::size_t queue_capacity)
    : path_(std::move(path)), queue_(queue_capacity) {
  partial_path_ = path_;
  partial_path_ += "." + std::to_string(::getpid()) + ".partial";
}

Result<std::unique_ptr<McapRecorder>> McapRecorder::open(const std::filesystem::path& path,
                                                         std::span<const RecordChannel> channels,
                                                         std::size_t queue_capacity) {
  std::unique_ptr<McapRecorder> r(new McapRecorder(path, queue_capacity));
  if (Status s = r->writer_.open(r->partial_path_); !s) return s;
  for (const RecordChannel& c : channels) {
    const Result<std::uint16_t> schema =
        r->writer_.add_schema(c.schema_name, "jsonschema", c.schema);
    if (!schema) return schema.status();
    const Result<std::uint16_t> channel = r->writer_.add_channel(*schema, c.topic, "json");
    if (!channel) return channel.status();
    r->channel_ids_.push_back(*channel);
  }
  r->sequence_.assign(channels.size(), 0);
  r->written_by_channel_.assign(channels.size(), 0);
  r->thread_ = std::thread([p = r.get()] { p->run(); });
  return r;
}

McapRecorder::~McapRecorder() {
  if (closed_) return;
  stop_thread();
  (void)writer_.close();
  std::error_code ec;
  std::filesystem::remove(partial_path_, ec);
}

void McapRecorder::stop_thread() {
  stop_.store(true, std::memory_order_release);
  signal_.fetch_add(1, std::memory_order_release);
  signal_.notify_one();
  if (thread_.joinable()) thread_.join();
}

bool McapRecorder::record(std::size_t channel_index, std::uint64_t log_time_ns,
                          std::shared_ptr<const std::string> payload) {
  if (channel_index >= channel_ids_.size() || failed() || stop_.load(std::memory_order_relaxed) ||
      !queue_.try_push(
          Item{static_cast<std::uint16_t>(channel_index), log_time_ns, std::move(payload)})) {
    dropped_.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  queued_.fetch_add(1, std::memory_order_relaxed);
  signal_.fetch_add(1, std::memory_order_release);
  signal_.notify_one();
  return true;
}

void McapRecorder::fail(const Status& s) {
  {
    std::lock_guard lock(stats_mutex_);
    error_ = s.message();
  }
  failed_.store(true, std::memory_order_release);
}

void McapRecorder::run() {
  while (true) {
    const std::uint32_t seen = signal_.load(std::memory_order_acquire);
    const bool stopping = stop_.load(std::memory_order_acquire);
    bool wrote = false;
    while (std::optional<Item> item = queue_.try_pop()) {
      wrote = true;
      if (failed()) {  // drain: the recording has stopped
        dropped_.fetch_add(1, std::memory_order_relaxed);
        continue;
      }
      const std::size_t i = item->channel;
      const Status s = writer_.write_message(channel_ids_[i], sequence_[i]++, item->log_time_ns,
                                             item->log_time_ns, *item->payload);
      if (!s) {
        fail(s);
        continue;
      }
      std::lock_guard lock(stats_mutex_);
      ++written_;
      ++written_by_channel_[i];
      bytes_ = writer_.stats().bytes;
    }
    if (stopping) return;  // everything pushed before stop_ was set has been popped
    if (!wrote) signal_.wait(seen);
  }
}

Status McapRecorder::close() {
  if (closed_) return close_status_;
  closed_ = true;
  stop_thread();
  Status s = writer_.close();
  if (s && !failed()) {
    std::error_code ec;
    std::filesystem::rename(partial_path_, path_, ec);
    if (ec) {
      s = Status(StatusCode::kUnavailable, "mcap: cannot rename '" + partial_path_.string() +
                                               "' to '" + path_.string() + "': " + ec.message());
    }
  }
  {
    std::lock_guard lock(stats_mutex_);
    bytes_ = writer_.stats().bytes;
    if (!s && error_.empty()) error_ = s.message();
    if (!error_.empty()) s = Status(StatusCode::kUnavailable, error_);
  }
  if (!s) failed_.store(true, std::memory_order_release);
  close_status_ = s;
  return s;
}

RecorderStats McapRecorder::stats() const {
  RecorderStats out;
  out.queued = queued_.load(std::memory_order_relaxed);
  out.dropped = dropped_.load(std::memory_order_relaxed);
  std::lock_guard lock(stats_mutex_);
  out.written = written_;
  out.bytes = bytes_;
  out.written_by_channel = written_by_channel_;
  out.error = error_;
  return out;
}

}  // namespace needlepick::pipeline
