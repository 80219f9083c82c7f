// The one form in which a component's configuration check names a bad field.
#pragma once

#include <stdexcept>
#include <string>
#include <string_view>

namespace needlepick {

/// `check(ok, field, problem)` throws std::invalid_argument("<component>: <field>: <problem>")
/// unless `ok`. One per validating function: `const FieldCheck require("marker tracker");`.
class FieldCheck {
 public:
  explicit FieldCheck(std::string_view component) : component_(component) {}

  void operator()(bool ok, std::string_view field, std::string_view problem) const {
    if (ok) return;
    std::string message = component_;
    message.append(": ").append(field).append(": ").append(problem);
    throw std::invalid_argument(message);
  }

 private:
  std::string component_;
};

}  // namespace needlepick
