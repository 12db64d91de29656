# deploy/: each deploy file is checked by a tool that exists here, as a ctest.
# systemd units: systemd-analyze verify (plus a parser; the parser alone where
# systemd-analyze cannot run). Kubernetes: a schema and reference check in
# Python (kubectl apply --dry-run=client needs an API server even in client
# mode), and `kubectl kustomize` where kubectl is installed. cron: a cron.d
# checker. Slurm and shell scripts: bash -n, shellcheck where installed, and
# dry runs with stand-in commands.
find_package(Python3 COMPONENTS Interpreter)
find_program(FLEETCAL_BASH bash)
find_program(FLEETCAL_SYSTEMD_ANALYZE systemd-analyze)
find_program(FLEETCAL_KUBECTL kubectl)

set(deploy ${CMAKE_CURRENT_SOURCE_DIR})
set(check ${deploy}/check)

function(deploy_test name)
  add_test(NAME ${name} COMMAND ${ARGN} WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(${name} PROPERTIES LABELS deploy TIMEOUT 120)
endfunction()

deploy_test(deploy_systemd_units ${FLEETCAL_BASH} ${check}/check_units.sh ${deploy}/systemd
  fleetcal-scheduler.service fleetcal-worker@0.service fleetcal-worker@7.service
  fleetcal-nightly.service fleetcal-nightly.timer)
# The checks must catch mistakes: a misspelt key (parser) ...
deploy_test(deploy_systemd_rejects_unknown_key ${FLEETCAL_BASH} ${check}/check_units.sh
  ${check}/testdata/units-bad-key fleetcal-bad@0.service)
set_tests_properties(deploy_systemd_rejects_unknown_key PROPERTIES
  PASS_REGULAR_EXPRESSION "unknown key ExecStrat")
if(FLEETCAL_SYSTEMD_ANALYZE)
  # ... and a bad value, which only systemd-analyze knows (and only warns of).
  deploy_test(deploy_systemd_rejects_bad_value ${FLEETCAL_BASH} ${check}/check_units.sh
    ${check}/testdata/units-bad-value fleetcal-bad@0.service)
  set_tests_properties(deploy_systemd_rejects_bad_value PROPERTIES
    PASS_REGULAR_EXPRESSION "FAIL fleetcal-bad@0.service: systemd-analyze warned")
endif()
deploy_test(deploy_systemd_install ${FLEETCAL_BASH} ${check}/check_install.sh)

if(Python3_Interpreter_FOUND)
  deploy_test(deploy_k8s_manifests ${Python3_EXECUTABLE} ${check}/check_k8s.py ${deploy}/k8s)
  deploy_test(deploy_cron ${Python3_EXECUTABLE} ${check}/check_cron.py ${deploy}/cron/fleetcal-nightly)
  deploy_test(deploy_checkers_test ${Python3_EXECUTABLE} ${check}/checks_test.py)
endif()
if(FLEETCAL_KUBECTL)
  deploy_test(deploy_k8s_kustomize ${FLEETCAL_KUBECTL} kustomize ${deploy}/k8s)
endif()

deploy_test(deploy_slurm ${FLEETCAL_BASH} ${check}/check_slurm.sh
  ${deploy}/slurm/fleetcal-workers.sbatch)
foreach(script install-systemd.sh check/check_units.sh check/check_slurm.sh check/check_install.sh)
  string(REGEX REPLACE "[/.]" "_" test_name "deploy_bash_n_${script}")
  deploy_test(${test_name} ${FLEETCAL_BASH} -n ${deploy}/${script})
endforeach()

# The sample run config and suite, through the project's own parsers.
if(TARGET fleetcal_jobs_config)
  fleetcal_add_test(deploy_config_test SOURCES config_test.cc LIBS fleetcal_jobs_config fleetcal_common
    LABELS deploy)
endif()
