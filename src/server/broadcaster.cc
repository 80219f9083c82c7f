#include "server/server_internal.h"

#include <iostream>

#include "pipeline/rt_thread.h"
#include "server/foxglove_messages.h"

namespace needlepick::server {

void Server::Impl::on_tick() {
  const Clock::time_point now = Clock::now();
  const Timestamp pace_now = pipeline::monotonic_now();
  robot = runner.robot();
  perception = runner.perception();
  task = runner.task();
  camera_stats = runner.camera();
  frame_checks = runner.frame_checks();
  frame = runner.frame();
  perceived = runner.perceived();

  // Command replies.
  auto answer = [&](Pending& p, const nlohmann::json& response) {
    if (p.notification && !p.http_reply) return;
    if (p.http_reply) {
      p.http_reply(response);
    } else if (auto s = p.session.lock()) {
      s->send_json(response);
    }
  };
  while (std::optional<pipeline::CommandReply> r = runner.poll_reply()) {
    auto it = pending.find(r->id);
    if (it == pending.end()) continue;
    if (r->status.is_ok()) {
      answer(it->second,
             rpc_result(it->second.rpc_id, {{"accepted", true}, {"task_state", r->state_after}}));
    } else {
      answer(it->second,
             rpc_error(it->second.rpc_id, rpc_code_for(r->status), r->status.message()));
    }
    pending.erase(it);
  }
  for (auto it = pending.begin(); it != pending.end();) {
    if (now > it->second.deadline) {
      answer(it->second,
             rpc_error(it->second.rpc_id, kNotAllowed, "no reply from the task thread"));
      it = pending.erase(it);
    } else {
      ++it;
    }
  }

  // Collect live sessions; drop stalled ones.
  std::vector<std::shared_ptr<Session>> live;
  for (auto it = sessions.begin(); it != sessions.end();) {
    std::shared_ptr<Session> s = it->second.lock();
    if (!s) {
      if (controller == it->first) controller = 0;
      it = sessions.erase(it);
      continue;
    }
    if (s->stalled()) {
      ++stats.stalled_disconnects;
      s->close(websocket::close_code::policy_error);
      if (controller == it->first) controller = 0;
      it = sessions.erase(it);
      continue;
    }
    live.push_back(std::move(s));
    ++it;
  }
  stats.clients = sessions.size();

  // Events → every client.
  while (std::optional<pipeline::RuntimeEvent> e = runner.poll_event()) {
    // Same clock as the telemetry stamps (wall time), so clients can order them.
    nlohmann::json params = {{"type", e->type}, {"stamp", wall_seconds()}};
    if (e->type == "task_state") {
      params["from"] = e->from;
      params["to"] = e->to;
      params["reason"] = e->reason;
      if (!e->detail.empty()) params["detail"] = e->detail;
    } else if (e->type == "task_finished") {
      params["outcome"] = e->detail;
      params["state"] = e->to;
      params["reason"] = e->reason;
    } else {
      params["level"] = e->level;
      params["message"] = e->reason + (e->detail.empty() ? "" : ": " + e->detail);
    }
    const auto text = std::make_shared<const std::string>(rpc_notification("event", params).dump());
    const std::string message = e->type == "task_state"
                                    ? e->from + " -> " + e->to + " (" + e->reason + ")"
                                    : e->reason + (e->detail.empty() ? "" : ": " + e->detail);
    std::shared_ptr<const std::string> fox;  // the foxglove.Log, built for the first subscriber
    std::uint64_t fox_log_ns = 0;
    if (config.recorder != nullptr) {
      fox_log_ns = wall_ns_of(e->stamp);
      fox = std::make_shared<const std::string>(foxglove_log(fox_log_ns, e->level, message).dump());
      config.recorder->record(kFoxgloveLogChannel - 1, fox_log_ns, fox);
    }
    for (const auto& s : live) {
      if (!s->foxglove()) {
        s->send(text, false, false);
        continue;
      }
      for (const auto& [sid, channel] : s->fox_subscriptions) {
        if (channel != kFoxgloveLogChannel) continue;
        if (!fox) {
          const std::uint64_t ns = wall_ns_of(e->stamp);
          fox_log_ns = ns;
          fox = std::make_shared<const std::string>(foxglove_log(ns, e->level, message).dump());
        }
        s->send(std::make_shared<const std::string>(foxglove_message_data(sid, fox_log_ns, *fox)),
                true, true);
      }
    }
  }

  // Telemetry (built lazily, once per topic per tick).
  const pipeline::PipelineTiming timing_now = runner.timing();
  std::map<std::string, std::shared_ptr<const std::string>> built;
  const double stamp = wall_seconds();
  auto topic_text = [&](const std::string& topic) {
    auto it = built.find(topic);
    if (it != built.end()) return it->second;
    nlohmann::json data;
    if (topic == "robot") data = robot_json(context, robot);
    if (topic == "needle") data = needle_json(context, perception);
    if (topic == "task") data = task_json(task);
    if (topic == "timing") data = timing_json(timing_now);
    if (topic == "camera") {
      if (frame.seq != last_camera_seq || !camera_text) {
        last_camera_seq = frame.seq;
        camera_text = std::make_shared<const std::string>(
            rpc_notification("telemetry", {{"topic", "camera"},
                                           {"stamp", stamp},
                                           {"data", camera_json(frame, perception, task)}})
                .dump());
      }
      built[topic] = camera_text;
      return camera_text;
    }
    auto text = std::make_shared<const std::string>(
        rpc_notification("telemetry", {{"topic", topic}, {"stamp", stamp}, {"data", data}}).dump());
    built[topic] = text;
    return text;
  };
  // Foxglove messages per channel, built lazily, once per tick.
  FoxgloveTick fox_tick;
  fox_tick.robot = &robot;
  fox_tick.perceived = &perceived;
  fox_tick.task = &task;
  fox_tick.timing = &timing_now;
  fox_tick.now = pace_now;
  fox_channels->begin(fox_tick);
  for (const auto& s : live) {
    if (s->foxglove()) {
      if (!s->fox_pacer.tick(pace_now)) continue;
      for (const auto& [sid, channel] : s->fox_subscriptions) {
        if (channel == kFoxgloveLogChannel) continue;  // sent with the events
        if (!s->fox_pacer.due(channel)) continue;
        if (const auto seq = fox_channels->seq(channel); seq && !s->fox_pacer.fresh(sid, *seq))
          continue;
        const std::optional<FoxgloveMessage>& m = fox_channels->message(channel);
        if (!m) continue;
        s->send(std::make_shared<const std::string>(foxglove_message_data(sid, m->ns, m->payload)),
                true, true);
      }
      continue;
    }
    for (const std::string& topic : kTopics) {
      if (topic == "scene") continue;
      if (!s->due(topic, now)) continue;
      if (topic == "camera" && frame.left.empty()) continue;
      s->send(topic_text(topic), false, true);
    }
  }

  // The recording: every channel, paced as for a session subscribed to all of them.
  if (config.recorder != nullptr && !config.recorder->failed()) {
    offer_due_channels(*fox_channels, recorder_pacer, pace_now,
                       [&](int id, const FoxgloveMessage& m) {
                         config.recorder->record(static_cast<std::size_t>(id - 1), m.ns,
                                                 std::make_shared<const std::string>(m.payload));
                       });
  }
  if (config.recorder != nullptr && config.recorder->failed() && !recorder_failure_reported) {
    // Once: the recording has stopped (a full disk, a failed write); the task goes on.
    recorder_failure_reported = true;
    const std::string why = "recording stopped: " + config.recorder->stats().error;
    std::cerr << "needlepick: " << why << "\n";
    const auto text = std::make_shared<const std::string>(
        rpc_notification(
            "event",
            {{"type", "log"}, {"stamp", wall_seconds()}, {"level", "error"}, {"message", why}})
            .dump());
    const std::uint64_t ns = wall_ns_of(pipeline::monotonic_now());
    const std::string log = foxglove_log(ns, "error", why).dump();
    for (const auto& s : live) {
      if (!s->foxglove()) {
        s->send(text, false, false);
        continue;
      }
      for (const auto& [sid, channel] : s->fox_subscriptions) {
        if (channel == kFoxgloveLogChannel) {
          s->send(std::make_shared<const std::string>(foxglove_message_data(sid, ns, log)), true,
                  true);
        }
      }
    }
  }

  timer.expires_after(kTick);
  timer.async_wait([self = shared_from_this()](beast::error_code ec) {
    if (!ec) self->on_tick();
  });
}

}  // namespace needlepick::server
