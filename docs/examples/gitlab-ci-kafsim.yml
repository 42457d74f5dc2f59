# .gitlab-ci.yml job: gate every merge request on the team's kafsim scenarios.
# GitLab shows the JUnit results in the merge request (artifacts:reports:junit); the report folder
# (index.md, a PNG and the MCAP recording of each failed case) is kept as a browsable artifact.
kafsim-scenarios:
  image: python:3.11
  variables:
    # kafsim is not on PyPI: the URL of your kafsim repository (YOUR-ORG/kafsim is a placeholder;
    # pin a tag or commit with @...), or a wheel: file:///.../kafsim-0.1.0-py3-none-any.whl
    KAFSIM_GIT: git+https://github.com/YOUR-ORG/kafsim.git
  script:
    - pip install "kafsim[cluster] @ ${KAFSIM_GIT}"
    - kafsim test scenarios/ --junit build/junit.xml --report build/kafsim-report
  artifacts:
    when: always                                  # also when a case failed
    expire_in: 2 weeks
    paths:
      - build/kafsim-report/
    reports:
      junit: build/junit.xml
