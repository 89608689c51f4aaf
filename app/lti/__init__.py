"""The LTI 1.3 tool (LTI Advantage): the course's exercises opened from an LMS, with deep linking and score passback.

:class:`app.lti.service.LtiService` puts the pieces together (``app/api/lti_routes.py`` serves it):

* :mod:`app.lti.registry` -- the platforms the instructor registered;
* :mod:`app.lti.keys` -- the tool's RSA key pair in the data folder and its JWKS (rotatable);
* :mod:`app.lti.platform_keys` -- the platforms' key sets, fetched when needed and cached;
* :mod:`app.lti.launch` -- the OIDC login and every check of a launch's id_token;
* :mod:`app.lti.accounts` -- who a launch signs in (a student made on first launch, or the instructor);
* :mod:`app.lti.deep_linking` -- Deep Linking 2.0: the choices and the signed response;
* :mod:`app.lti.passback` -- Assignment and Grade Services: the score queue, tokens and the worker;
* :mod:`app.lti.pages` -- the refusal, picker and self-posting pages;
* :mod:`app.lti.claims` -- the claim names, roles and scopes of the specifications.

It uses the course package (``app/course``) and the store's tables (:mod:`app.store.lti_models`); the course
package does not import it: score passback is a hook on the course's context.
"""
