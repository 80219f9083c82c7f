# kinematics benchmark vs KDL
