// Recording of the Foxglove channels to an MCAP file without ever blocking the producer: a
// bounded single-producer queue to a writer thread that owns the file (record::McapWriter).
// A full queue drops the message and counts it; a failed write (a full disk) stops the
// recording and is reported. The file is written as `<path>.<pid>.partial` beside `path` and
// renamed to `path` when close() finishes it: an existing file at `path` is replaced only by a
// finished recording, and a recorder destroyed without close() (a start-up that failed after
// it opened) deletes its partial file.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "core/spsc_queue.h"
#include "core/status.h"
#include "record/mcap_writer.h"

namespace needlepick::pipeline {

/// One recorded channel: JSON messages with a JSON schema (MCAP "json" / "jsonschema").
struct RecordChannel {
  std::string topic;
  std::string schema_name;
  std::string schema;  // JSON Schema text
};

struct RecorderStats {
  std::uint64_t queued = 0;  // accepted by record()
  /// Refused by record() (queue full, the recording stopped), or queued and then discarded
  /// because a write had failed.
  std::uint64_t dropped = 0;
  /// Handed to the MCAP writer. After a clean close, exactly what the file holds; after a failed
  /// write, an upper bound (the failed chunk's messages are counted) for a file left unfinished.
  std::uint64_t written = 0;
  std::uint64_t bytes = 0;  // the file's size so far (at close: final)
  /// Messages written, by channel (in the order the channels were given).
  std::vector<std::uint64_t> written_by_channel;
  /// Why the recording stopped ("" while it runs or after a clean close).
  std::string error;
};

class McapRecorder {
 public:
  /// Creates `path` (truncating it), writes the schemas and channels, starts the writer thread.
  /// Error naming the path when it cannot be created or written.
  static Result<std::unique_ptr<McapRecorder>> open(const std::filesystem::path& path,
                                                    std::span<const RecordChannel> channels,
                                                    std::size_t queue_capacity = 4096);
  ~McapRecorder();  // without close(): stops the thread and deletes the partial file
  McapRecorder(const McapRecorder&) = delete;
  McapRecorder& operator=(const McapRecorder&) = delete;

  /// From the one producer thread: queues message `payload` of channel `channel_index` (its
  /// index in the list given to open) logged at `log_time_ns` (ns since the epoch). Never
  /// blocks; false, counted as dropped, when the queue is full or the recording has stopped.
  bool record(std::size_t channel_index, std::uint64_t log_time_ns,
              std::shared_ptr<const std::string> payload);

  /// Writes what is queued, finishes the file (summary, index, footer), stops the thread and
  /// renames the file to path(). Idempotent; the error of a failed recording (the unfinished
  /// file is then left under its partial name, which the error names), else ok.
  Status close();

  /// True once a write failed (the recording stopped); stats().error says why.
  bool failed() const { return failed_.load(std::memory_order_acquire); }
  RecorderStats stats() const;
  const std::filesystem::path& path() const { return path_; }

 private:
  struct Item {
    std::uint16_t channel = 0;
    std::uint64_t log_time_ns = 0;
    std::shared_ptr<const std::string> payload;
  };
  McapRecorder(std::filesystem::path path, std::size_t queue_capacity);
  void run();
  void fail(const Status& s);

  void stop_thread();

  std::filesystem::path path_, partial_path_;
  record::McapWriter writer_;
  std::vector<std::uint16_t> channel_ids_;
  std::vector<std::uint32_t> sequence_;
  SpscQueue<Item> queue_;
  std::atomic<std::uint32_t> signal_{0};
  std::atomic<bool> stop_{false}, failed_{false};
  std::atomic<std::uint64_t> queued_{0}, dropped_{0};
  mutable std::mutex stats_mutex_;  // the writer thread's figures; never taken by record()
  std::vector<std::uint64_t> written_by_channel_;
  std::uint64_t written_ = 0, bytes_ = 0;
  std::string error_;
  std::thread thread_;
  bool closed_ = false;
  Status close_status_;
};

}  // namespace needlepick::pipeline
