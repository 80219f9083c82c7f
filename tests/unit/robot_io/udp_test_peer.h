// A raw UDP endpoint on 127.0.0.1 for tests: plays the robot against the dvrk client, the client
// against the streamer, or a hostile sender. Waiting is by polling with a generous wall-clock
// timeout for an event, never an assertion on timing.
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wnull-dereference"  // g++ 12 false positive inside Asio
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/udp.hpp>
#pragma GCC diagnostic pop

namespace needlepick::testing {

class UdpTestPeer {
 public:
  using udp = boost::asio::ip::udp;

  UdpTestPeer() : UdpTestPeer("127.0.0.1", 0) {}
  /// Bound to `address`:`port` (another loopback address such as 127.0.0.2 plays another host).
  UdpTestPeer(const std::string& address, std::uint16_t port)
      : socket_(io_, udp::endpoint(boost::asio::ip::make_address(address), port)) {
    socket_.non_blocking(true);
  }

  std::uint16_t port() const { return socket_.local_endpoint().port(); }
  /// The sender of the last datagram received.
  const udp::endpoint& last_sender() const { return last_sender_; }

  void send_to(std::string_view datagram, std::uint16_t port) {
    socket_.send_to(boost::asio::buffer(datagram.data(), datagram.size()),
                    udp::endpoint(boost::asio::ip::make_address("127.0.0.1"), port));
  }
  /// Replies to the last sender, as sawSocketStreamer does.
  void reply(std::string_view datagram) {
    socket_.send_to(boost::asio::buffer(datagram.data(), datagram.size()), last_sender_);
  }

  /// The next datagram, or nothing if none arrives within `timeout`.
  std::optional<std::string> receive(
      std::chrono::milliseconds timeout = std::chrono::milliseconds(2000)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    do {
      if (std::optional<std::string> d = try_receive()) return d;
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    } while (std::chrono::steady_clock::now() < deadline);
    return std::nullopt;
  }

  /// Everything that arrives until `quiet` passes without a datagram.
  std::vector<std::string> drain(std::chrono::milliseconds quiet = std::chrono::milliseconds(50)) {
    std::vector<std::string> out;
    while (std::optional<std::string> d = receive(quiet)) out.push_back(std::move(*d));
    return out;
  }

  std::optional<std::string> try_receive() {
    boost::system::error_code ec;
    const std::size_t n = socket_.receive_from(boost::asio::buffer(buffer_), last_sender_, 0, ec);
    if (ec) return std::nullopt;
    return std::string(buffer_.data(), n);
  }

 private:
  boost::asio::io_context io_;
  udp::socket socket_;
  udp::endpoint last_sender_;
  std::vector<char> buffer_ = std::vector<char>(65536);
};

}  // namespace needlepick::testing
