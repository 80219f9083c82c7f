#include "calibration/transform_file.h"

#include <opencv2/core.hpp>
#include <stdexcept>

#include "core/config.h"

namespace needlepick {

void save_transform(const std::filesystem::path& path, const std::string& name, const Pose& X,
                    const std::map<std::string, double>& metadata) {
  cv::FileStorage fs;
  if (!fs.open(path.string(), cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML)) {
    throw std::runtime_error("cannot write " + path.string());
  }
  cv::Mat M(4, 4, CV_64F);
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) M.at<double>(r, c) = X.matrix()(r, c);
  }
  fs << name << M;
  for (const auto& [key, value] : metadata) fs << key << value;
  fs.release();
}

Pose load_transform(const std::filesystem::path& path, const std::string& name) {
  if (!std::filesystem::exists(path)) throw ConfigError(path.string(), "", "file does not exist");
  cv::FileStorage fs;
  try {
    if (!fs.open(path.string(), cv::FileStorage::READ)) {
      throw ConfigError(path.string(), "", "cannot be read as OpenCV FileStorage YAML");
    }
  } catch (const cv::Exception& e) {
    throw ConfigError(path.string(), "", std::string("corrupt YAML: ") + e.what());
  }
  const cv::FileNode node = fs[name];
  if (node.empty()) throw ConfigError(path.string(), name, "missing");
  cv::Mat M;
  try {
    node >> M;
  } catch (const cv::Exception& e) {
    throw ConfigError(path.string(), name, std::string("not a matrix: ") + e.what());
  }
  if (M.rows != 4 || M.cols != 4 || M.channels() != 1) {
    throw ConfigError(path.string(), name, "expected a 4x4 matrix");
  }
  M.convertTo(M, CV_64F);
  Eigen::Matrix4d E;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) E(r, c) = M.at<double>(r, c);
  }
  if (!is_rigid_transform(E, 1e-6)) {
    throw ConfigError(path.string(), name,
                      "not a finite rigid transform (rotation must be orthonormal with det +1)");
  }
  Pose X;
  X.matrix() = E;
  return X;
}

}  // namespace needlepick
